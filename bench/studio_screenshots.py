"""Screenshots of every screen of the web studio, for docs/img/studio-*.png.

Starts a real ``rewrite serve`` (embedded, one worker, an API key) on the bundled sample, drives
the studio in headless Chromium (tests/studio_browser.py) through the key prompt, a bad upload,
a subject and its coverage report, a line in progress and its result with the timeline, a batch,
the job list and /docs, at 1280x800 and at a phone's width (390 px)::

    OMP_NUM_THREADS=1 .venv/bin/python -m bench.studio_screenshots   # about a minute
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
from studio_browser import (PHONE, chromium, create_subject, dub_line, enter_key,
                            wait_for, wait_subject_ready)
from test_service_harness import HELD_OUT, KEY_A, Backend, Service, transcript, video, write_wav

OUT = ROOT / "docs" / "img"
FOOTAGE = ("bgwb7a", "praxzp", "lbaq5s", "swih6n", "bbbm1s", "pgbrzn")


def shoot(driver, name: str, full: bool = True) -> None:
    """Save the page as docs/img/studio-NAME.png; ``full``: the whole page, not only the window."""
    width, height = driver.execute_script("return [window.innerWidth, window.innerHeight]")
    outer = driver.get_window_size()
    if full:
        page = driver.execute_script("return document.documentElement.scrollHeight")
        driver.set_window_size(outer["width"], outer["height"] - height + min(page, 2400))
        time.sleep(0.3)
    driver.save_screenshot(str(OUT / f"studio-{name}.png"))
    driver.set_window_size(outer["width"], outer["height"])
    print(f"docs/img/studio-{name}.png")


def main() -> None:
    from selenium.webdriver.common.by import By

    OUT.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="studio-shots-") as tmp:
        root = Path(tmp)
        service = Service(Backend("embedded", {"REWRITE_WARM_UP": "false"}, None, split=False), root / "data", workers=1)
        try:
            service.start()
            with chromium(root) as driver:
                driver.get(service.url + "/")
                wait_for(lambda: driver.find_element(By.ID, "key-screen").is_displayed(), 10, "the key prompt")
                shoot(driver, "key", full=False)
                enter_key(driver, KEY_A)
                wait_for(lambda: driver.find_element(By.ID, "subjects-screen").is_displayed(), 10, "the studio")

                notes = root / "notes.txt"
                notes.write_text("not a video\n")
                create_subject(driver, "bad", [notes], [])
                wait_for(lambda: driver.find_element(By.ID, "subject-videos-error").text, 15, "the error")
                shoot(driver, "error", full=False)

                create_subject(driver, "grid s1", [video(c) for c in FOOTAGE],
                               [transcript(c).read_text().strip() for c in FOOTAGE])
                wait_subject_ready(driver, 300)
                shoot(driver, "subject")

                line = write_wav(root / "bbaf2n.wav", (HELD_OUT[0],))
                driver.get(service.url + "/#line")
                dub_line(driver, line, transcript(HELD_OUT[0]).read_text().strip())
                wait_for(lambda: driver.execute_script(
                    "return document.getElementById('original-video')?.readyState >= 2"), 20, "the videos")
                driver.execute_script("document.getElementById('dubbed-video').currentTime = 1.2")
                phones = driver.find_elements(By.CSS_SELECTOR, "#line-job .seg.phone")
                phones[len(phones) // 2].click()
                time.sleep(1)
                shoot(driver, "result")

                driver.get(service.url + "/#batch")
                wait_for(lambda: driver.execute_script(
                    "return document.getElementById('batch-subject').value.startsWith('sub')"), 10, "a subject")
                audios = [write_wav(root / f"{clip}.wav", (clip,)) for clip in HELD_OUT[1:]]
                driver.find_element(By.ID, "batch-audio").send_keys("\n".join(map(str, audios)))
                for index, clip in enumerate(HELD_OUT[1:]):
                    driver.find_element(By.ID, f"batch-transcript-{index}").send_keys(transcript(clip).read_text().strip())
                driver.find_element(By.CSS_SELECTOR, "#batch-form button[type=submit]").click()
                wait_for(lambda: driver.execute_script(
                    "return [...document.querySelectorAll('#batch-rows .state')].some((s) => s.textContent === 'running')"),
                    60, "a running batch job")
                shoot(driver, "batch")

                driver.get(service.url + "/#jobs")
                wait_for(lambda: driver.find_elements(By.CSS_SELECTOR, "#job-rows tr"), 10, "the job list")
                shoot(driver, "jobs", full=False)
                wait_for(lambda: not driver.execute_script(
                    "return [...document.querySelectorAll('#job-rows .state')].some((s) => !/succeeded|failed|canceled/.test(s.textContent))"),
                    180, "the batch to end")

                driver.set_window_size(*PHONE)
                driver.get(service.url + "/#line")
                wait_for(lambda: driver.find_element(By.ID, "line-screen").is_displayed(), 10, "the line screen")
                driver.find_element(By.CSS_SELECTOR, "#job-rows")  # the poller has run
                time.sleep(1.5)
                shoot(driver, "phone")

                driver.set_window_size(1280, 800)
                driver.get(service.url + "/docs")
                wait_for(lambda: driver.find_elements(By.CSS_SELECTOR, ".opblock"), 20, "Swagger UI")
                shoot(driver, "docs", full=False)
        finally:
            service.stop()


if __name__ == "__main__":
    main()
