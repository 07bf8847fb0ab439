"""The web studio (``app.routers.studio``) in a real headless Chromium against a real ``rewrite serve``
(embedded SQLite + SqliteHuey, one worker, the real pipeline on the bundled sample): the key
prompt, a bad upload showing the API's message at its field, a subject built from the sample
with its coverage report, a line dubbed with progress, the result with its timeline and the
download; plus the studio's JSON endpoints and ``/docs`` served without a CDN."""

from __future__ import annotations

import os
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest

from rewrite.subject.visemes import VISEME_OF
from studio_browser import chromium, create_subject, dub_line, enter_key, have_browser, text_of, wait_for, wait_subject_ready
from test_service_harness import HELD_OUT, KEY_A, KEY_B, Backend, Service, transcript, video, write_wav

FOOTAGE = ("bgwb7a", "praxzp")  # 6 s of footage: enough for a subject with a coverage report
LINE = HELD_OUT[0]


@dataclass
class Studio:
    service: Service
    driver: Any
    downloads: Path
    tmp: Path


@pytest.fixture(scope="module")
def studio(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Studio]:
    if not have_browser():
        if os.environ.get("CI"):  # CI must not lose these tests silently
            pytest.fail("chromium and chromium-driver are missing on CI; .ci/run installs them")
        pytest.skip("chromium and chromium-driver are not installed (apt-get install chromium chromium-driver; "
                    ".ci/run installs them)")
    root = tmp_path_factory.mktemp("studio")
    downloads = root / "downloads"
    downloads.mkdir()
    # No warm-up: the first job pays the one-off costs instead, sooner than a warm-up and a job.
    service = Service(Backend("embedded", {"REWRITE_WARM_UP": "false"}, None, split=False), root / "data", workers=1)
    try:
        service.start()
        with chromium(downloads) as driver:
            driver.get(service.url + "/")
            yield Studio(service, driver, downloads, root)
    finally:
        service.stop()


def _api(studio: Studio, path: str, key: str = KEY_A, **kwargs: Any) -> httpx.Response:
    headers = {"Authorization": f"Bearer {key}", **kwargs.pop("headers", {})}
    return httpx.request(kwargs.pop("method", "GET"), studio.service.url + path, headers=headers, timeout=30, **kwargs)


def test_studio_end_to_end(studio: Studio) -> None:
    """Key, bad upload, subject, line, progress, result, timeline, download, delete: in this order."""
    from selenium.webdriver.common.by import By

    driver = studio.driver
    # The key prompt: a wrong key gets the API's 401 message, the right one opens the studio.
    wait_for(lambda: driver.find_element(By.ID, "key-screen").is_displayed(), 10, "the key prompt")
    enter_key(driver, "not-a-key")
    wait_for(lambda: "not valid" in text_of(driver, "key-input-error"), 10, "the 401 message")
    enter_key(driver, KEY_A)
    wait_for(lambda: driver.find_element(By.ID, "subjects-screen").is_displayed(), 10, "the subjects screen")
    assert driver.execute_script("return sessionStorage.getItem('rewrite.apiKey')") == KEY_A

    # A text file as footage: the API's 415 message, next to the footage field.
    notes = studio.tmp / "notes.txt"
    notes.write_text("not a video\n")
    create_subject(driver, "bad", [notes], [])
    message = wait_for(lambda: text_of(driver, "subject-videos-error"), 15, "the upload error")
    api = _api(studio, "/v1/subjects", files=[("video", ("notes.txt", notes.read_bytes()))], method="POST")
    assert api.status_code == 415 and message == api.json()["error"]["message"]
    assert driver.find_element(By.ID, "subject-videos").get_attribute("aria-invalid") == "true"

    # The sample footage with transcripts: analysis progress, then the coverage report.
    create_subject(driver, "grid s1", [video(c) for c in FOOTAGE], [transcript(c).read_text().strip() for c in FOOTAGE])
    wait_for(lambda: driver.execute_script("return document.querySelector('#subject-detail progress') !== null"),
             20, "the analysis progress")
    wait_subject_ready(driver, 150)
    detail = text_of(driver, "subject-detail")
    assert "Record these sentences next" in detail and "Gaps" in detail
    assert driver.execute_script("return document.querySelectorAll('#subject-detail .viseme-bars .bar').length") == 26

    # Recording a line in the page (Chromium's synthetic microphone): it becomes the line's audio.
    driver.get(studio.service.url + "/#line")
    driver.find_element(By.ID, "record-button").click()
    wait_for(lambda: "recording" in text_of(driver, "record-state"), 10, "the recording to start")
    driver.find_element(By.ID, "record-button").click()
    wait_for(lambda: "recorded" in text_of(driver, "record-state"), 10, "the recording")
    assert driver.execute_script("return document.getElementById('record-preview').src.startsWith('blob:')")

    # A line with its transcript: progress moves through the stages, then the result.
    audio = write_wav(studio.tmp / "line.wav", (LINE,))
    seen = dub_line(driver, audio, transcript(LINE).read_text().strip())
    assert driver.execute_script("return document.querySelector('#line-job .error')") is None, text_of(driver, "line-job")
    values = [value for _label, value in seen]
    assert len(set(values)) >= 3 and values == sorted(values), seen  # it moved, and only forwards
    stages = {name for label, _ in seen for name in re.findall(r"(segment|select|render)", label)}
    assert stages == {"segment", "select", "render"}, seen  # each stage shown, running or with its time

    wait_for(lambda: "Line line.wav succeeded" in text_of(driver, "toasts"), 10, "the notice that it ended")
    job_id = driver.execute_script("return document.getElementById('line-job').dataset.job")
    job = _api(studio, f"/v1/jobs/{job_id}").json()
    assert job["state"] == "succeeded"
    timeline = _api(studio, f"/v1/jobs/{job_id}/timeline").json()
    # The timeline shows every word and phone of the alignment, and the video plays the result.
    assert driver.execute_script("return document.querySelectorAll('#line-job .seg.word').length") == len(timeline["words"])
    assert driver.execute_script("return document.querySelectorAll('#line-job .seg.phone').length") == len(timeline["phones"])
    duration = wait_for(lambda: driver.execute_script("const v = document.getElementById('dubbed-video');"
                                                      "return v.readyState >= 1 ? v.duration : 0"), 20, "the video")
    assert abs(duration - timeline["duration"]) < 0.2
    assert wait_for(lambda: driver.execute_script("return document.getElementById('original-video').readyState"), 20,
                    "the original")
    # A phone: the video seeks to it, the detail names the footage clip its mouth came from.
    index = next(i for i, p in enumerate(timeline["phones"]) if p["phone"] not in ("sil", "sp"))
    driver.find_element(By.CSS_SELECTOR, f"#line-job .seg.phone[data-index='{index}']").click()
    phone = timeline["phones"][index]
    source = phone["source"]
    assert f"{source['video']}, frames {source['frames'][0]}" in text_of(driver, "phone-detail")
    at = driver.execute_script("return document.getElementById('dubbed-video').currentTime")
    assert abs(at - phone["start"]) < 0.05
    driver.find_element(By.XPATH, "//button[text()='Play this footage clip']").click()
    wait_for(lambda: driver.execute_script("return document.getElementById('source-video').readyState >= 1"), 20,
             "the footage clip")

    # The download is the service's mp4, byte for byte.
    driver.find_element(By.CSS_SELECTOR, "#line-job a[data-download='result.mp4']").click()
    saved = wait_for(lambda: [p for p in studio.downloads.glob("*.mp4")], 20, "the download")[0]
    wait_for(lambda: saved.stat().st_size == int(_api(studio, f"/v1/jobs/{job_id}/result").headers["content-length"]),
             10, "the download to complete")
    assert saved.read_bytes() == _api(studio, f"/v1/jobs/{job_id}/result").content
    links = driver.execute_script("return [...document.querySelectorAll('#line-job a[data-download]')]"
                                  ".map((a) => a.dataset.download)")
    assert set(links) == {"result.mp4", *job["artifacts"]}
    # The page loads from this service only (its CSP), and nothing it does breaks that policy.
    assert "default-src 'self'" in httpx.get(studio.service.url + "/", timeout=10).headers["content-security-policy"]
    violations = [e for e in driver.get_log("browser") if "Content Security Policy" in e["message"]]
    assert violations == [], violations


def test_studio_endpoints(studio: Studio) -> None:
    """The JSON and media the studio reads, checked against the artifacts they come from."""
    jobs = _api(studio, "/v1/jobs?kind=dub&state=succeeded").json()["items"]
    subjects = _api(studio, "/v1/subjects").json()["items"]
    if not jobs:  # run alone: make the dub the end-to-end test would have left
        pytest.skip("needs the end-to-end test's subject (run the module)")
    subject = next(s for s in subjects if s["state"] == "ready")
    job = _api(studio, "/v1/jobs", method="POST", data={"subject_id": subject["id"]},
               files={"audio": ("l.wav", write_wav(studio.tmp / "l2.wav", (HELD_OUT[1],)).read_bytes())}).json()
    assert _api(studio, f"/v1/jobs/{job['id']}/timeline").status_code == 409  # not finished yet
    deleted = _api(studio, f"/v1/jobs/{job['id']}", method="DELETE")
    assert deleted.status_code == 409 and deleted.json()["error"]["code"] == "job_active"
    _api(studio, f"/v1/jobs/{job['id']}/cancel", method="POST")
    wait_for(lambda: _api(studio, f"/v1/jobs/{job['id']}").json()["state"] == "canceled", 30, "the cancel")

    # The job list shows it ended; its Delete button removes it from the page and from the API.
    driver = studio.driver
    driver.get(studio.service.url + "/#jobs")
    row = f"#job-rows tr[data-job='{job['id']}']"
    wait_for(lambda: driver.execute_script(f"return document.querySelector(\"{row} button.danger\")"), 10,
             "the ended job's Delete button").click()
    wait_for(lambda: not driver.execute_script(f"return document.querySelector(\"{row}\")"), 10, "the row to go")
    assert _api(studio, f"/v1/jobs/{job['id']}").status_code == 404
    assert not (studio.service.data_dir / "jobs" / job["id"]).exists()

    job = jobs[0]
    timeline = _api(studio, f"/v1/jobs/{job['id']}/timeline").json()
    selection = _api(studio, f"/v1/jobs/{job['id']}/artifacts/selection.json").json()
    assert len(timeline["phones"]) == len(selection["selection"])
    for phone, row in zip(timeline["phones"], selection["selection"]):
        assert phone["viseme"] == VISEME_OF["sil" if phone["phone"] == "sp" else phone["phone"]]
        assert phone["source"]["video"] == row["video"] and phone["source"]["frames"] == row["frames"]
        assert abs(phone["start"] - row["start"]) < 1e-3
    assert timeline["selection"]["cost"] == selection["cost"]
    assert _api(studio, f"/v1/jobs/{job['id']}/timeline", key=KEY_B).status_code == 404  # another key's job

    video_id = timeline["phones"][1]["source"]["video"]
    footage = _api(studio, f"/v1/subjects/{job['subject_id']}/footage/{video_id}", headers={"Range": "bytes=0-99"})
    assert footage.status_code == 206 and footage.content[4:8] == b"ftyp"
    missing = _api(studio, f"/v1/subjects/{job['subject_id']}/footage/nope")
    assert missing.status_code == 404 and video_id in missing.json()["error"]["message"]
    assert _api(studio, f"/v1/subjects/{job['subject_id']}/footage/{video_id}", key=KEY_B).status_code == 404
    analysis = _api(studio, f"/v1/jobs/{subject['job']['id']}", method="DELETE")
    assert analysis.status_code == 409 and analysis.json()["error"]["code"] == "subject_job"


def test_docs_work_offline(studio: Studio) -> None:
    """/docs loads Swagger UI from this service only, and it renders the API's operations."""
    from selenium.webdriver.common.by import By

    page = httpx.get(studio.service.url + "/docs", timeout=10).text
    assert not re.findall(r"(?:src|href)=\"(https?:)?//", page), page
    studio.driver.get(studio.service.url + "/docs")
    wait_for(lambda: studio.driver.find_elements(By.CSS_SELECTOR, ".opblock"), 20, "Swagger UI's operations")
    paths = {e.text for e in studio.driver.find_elements(By.CSS_SELECTOR, ".opblock-summary-path")}
    assert "/v1/jobs/{job_id}/timeline" in {p.replace("\u200b", "") for p in paths}


def test_every_screen_labelled_and_fits(studio: Studio) -> None:
    """Every control of every screen has a label, and no screen scrolls sideways at 1280x800 or at
    a phone's width (390 px)."""
    from studio_browser import DESKTOP, PHONE

    driver = studio.driver
    unlabelled_js = ("return [...document.querySelectorAll('.screen:not([hidden]) :is(input, select, textarea, button)')]"
                     ".filter((c) => c.offsetParent !== null && !(c.labels && c.labels.length)"
                     " && !c.getAttribute('aria-label') && !c.textContent.trim()).map((c) => c.outerHTML)")
    try:
        for size in (DESKTOP, PHONE):
            driver.set_window_size(*size)
            for screen in ("subjects", "line", "batch", "jobs"):
                driver.get(f"{studio.service.url}/#{screen}")
                wait_for(lambda: driver.execute_script(f"return !document.getElementById('{screen}-screen').hidden"),
                         10, f"the {screen} screen")
                assert driver.execute_script(unlabelled_js) == [], (size, screen)
                overflow = driver.execute_script("return document.documentElement.scrollWidth - window.innerWidth")
                assert overflow <= 0, (size, screen, overflow)
        # The keyboard alone reaches every control of the line form, in reading order.
        from selenium.webdriver.common.action_chains import ActionChains
        from selenium.webdriver.common.keys import Keys

        driver.set_window_size(*DESKTOP)
        driver.get(f"{studio.service.url}/#line")
        wait_for(lambda: driver.execute_script("return !document.getElementById('line-screen').hidden"), 10, "line")
        driver.find_element("css selector", "nav a[data-screen='line']").click()
        reached = []
        for _ in range(25):
            ActionChains(driver).send_keys(Keys.TAB).perform()
            reached.append(driver.execute_script("const e = document.activeElement;"
                                                 "return e.id || (e.type === 'submit' ? e.form.id + ':submit' : e.tagName)"))
        wanted = ["line-subject", "line-audio", "record-button", "line-transcript", "line-alpha", "line-compare",
                  "line-form:submit"]
        positions = [reached.index(name) for name in wanted if name in reached]
        assert len(positions) == len(wanted) and positions == sorted(positions), reached
    finally:
        driver.set_window_size(*DESKTOP)
