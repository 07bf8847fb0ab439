"""Driving the web studio in a real headless Chromium (Debian's ``chromium`` + ``chromium-driver``
through Selenium), shared by ``tests/test_studio.py`` and ``bench/studio_screenshots.py``.

No browser is downloaded: Selenium is given Debian's binaries, and Chromium starts with a fresh
profile and everything that would reach the network at start-up turned off.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from support import wait_for

CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"
DESKTOP = (1280, 800)
PHONE = (390, 844)


def have_browser() -> bool:
    return Path(CHROMIUM).exists() and Path(CHROMEDRIVER).exists()


@contextmanager
def chromium(downloads: Path, size: tuple[int, int] = DESKTOP) -> Iterator[Any]:
    """A headless Chromium under Selenium that saves downloads in ``downloads``."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    profile = tempfile.mkdtemp(prefix="rewrite-chromium-")
    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-dev-shm-usage",
                "--autoplay-policy=no-user-gesture-required", f"--user-data-dir={profile}",
                # a synthetic microphone, allowed without a prompt: recording a line can be tested
                "--use-fake-device-for-media-stream", "--use-fake-ui-for-media-stream",
                f"--window-size={size[0]},{size[1]}"):
        options.add_argument(arg)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})  # the console, for CSP violations
    options.add_experimental_option("prefs", {"download.default_directory": str(downloads),
                                              "download.prompt_for_download": False})
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=options)
    try:
        driver.execute_cdp_cmd("Page.setDownloadBehavior", {"behavior": "allow", "downloadPath": str(downloads)})
        driver.set_window_size(*size)
        yield driver
    finally:
        driver.quit()
        shutil.rmtree(profile, ignore_errors=True)


def text_of(driver: Any, element_id: str) -> str:
    return driver.execute_script("const e = document.getElementById(arguments[0]); return e ? e.textContent : '';",
                                 element_id)


def enter_key(driver: Any, key: str) -> None:
    from selenium.webdriver.common.by import By

    box = driver.find_element(By.ID, "key-input")
    box.clear()
    box.send_keys(key)
    driver.find_element(By.CSS_SELECTOR, "#key-form button[type=submit]").click()


def create_subject(driver: Any, name: str, videos: list[Path], transcripts: list[str]) -> None:
    """Fill in and send the new-subject form (files chosen, one transcript each)."""
    from selenium.webdriver.common.by import By

    driver.get(driver.current_url.split("#")[0] + "#subjects")
    driver.execute_script("document.getElementById('subject-form').reset()")  # a file input adds to its files
    driver.find_element(By.ID, "subject-name").send_keys(name)
    driver.find_element(By.ID, "subject-videos").send_keys("\n".join(str(v) for v in videos))
    for index, text in enumerate(transcripts):
        driver.find_element(By.ID, f"subject-transcript-{index}").send_keys(text)
    driver.find_element(By.CSS_SELECTOR, "#subject-form button[type=submit]").click()


def wait_subject_ready(driver: Any, timeout: float) -> None:
    wait_for(lambda: driver.execute_script(
        "return document.querySelector('#subject-detail .coverage .suggestions li') !== null"), timeout,
        "the subject's coverage report")


def dub_line(driver: Any, audio: Path, transcript: str | None, compare: bool = True) -> list[tuple[str, float]]:
    """Send the line form and follow the progress until the result shows; returns the (label,
    value) pairs of the progress seen, in order, without repeats."""
    from selenium.webdriver.common.by import By

    driver.get(driver.current_url.split("#")[0] + "#line")
    wait_for(lambda: driver.execute_script("return document.getElementById('line-subject').value.startsWith('sub')"),
             10, "a subject to choose")
    driver.execute_script("document.getElementById('line-audio').value = ''")
    driver.find_element(By.ID, "line-audio").send_keys(str(audio))
    if transcript:
        driver.find_element(By.ID, "line-transcript").send_keys(transcript)
    box = driver.find_element(By.ID, "line-compare")
    if box.is_selected() != compare:
        box.click()
    driver.find_element(By.CSS_SELECTOR, "#line-form button[type=submit]").click()
    seen: list[tuple[str, float]] = []

    def progressed() -> bool:
        sample = driver.execute_script(
            "const p = document.querySelector('#line-job progress');"
            "const l = document.querySelector('#line-job .progress-block label');"
            "const t = document.querySelector('#line-job .progress-block .stages');"
            "return p ? [l.textContent + (t ? ' | ' + t.textContent : ''), p.value] : null;")
        if sample and (not seen or tuple(sample) != seen[-1]):
            seen.append((sample[0], float(sample[1])))
        return driver.execute_script("return document.querySelector('#line-job .timeline .seg.phone') !== null"
                                     " || document.querySelector('#line-job .error') !== null")

    wait_for(progressed, 120, "the dub's result", every=0.05)
    return seen
