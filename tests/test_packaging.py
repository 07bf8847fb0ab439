"""The runtime wheel holds the library and the service, not the development tools (issue #17)."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEV_MODULES = ("synth.py", "train.py", "g2p_train.py", "corpus.py")


def test_the_wheel_has_no_development_module(tmp_path):
    # built from a copy of the checkout's files: an in-tree build/ may hold modules moved away since
    listed = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                            capture_output=True, text=True, check=True).stdout.split()
    source = tmp_path / "source"
    for name in listed:
        if name.split("/")[0] not in ("models", "docs", "docker") and (ROOT / name).is_file():
            (source / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, source / name)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", str(tmp_path), str(source)],
                   check=True, timeout=300)
    (wheel,) = tmp_path.glob("video_rewrite-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "rewrite/audio/segmenter.py" in names and "rewrite/subject/build.py" in names  # the library is there
    top = {name.split("/")[0] for name in names}
    assert not top & {"tools", "tests", "bench"}, sorted(top)
    assert not [n for n in names if n.startswith("rewrite/") and n.rsplit("/", 1)[-1] in DEV_MODULES]
