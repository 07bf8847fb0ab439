"""The fixed train / held-out split of the GRID s1 corpus used by every benchmark and by training.

Of the 900 ids sorted, every 10th is held out: never used to train acoustic models, never part of a
benchmark subject. The bundled sample's ``held_out`` clips are in this held-out set.
"""

from __future__ import annotations

import os
from pathlib import Path

GRID_DIR = Path(os.environ.get("REWRITE_GRID_DIR", Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "grid_s1"))


def all_ids(grid_dir: Path = GRID_DIR) -> list[str]:
    return sorted(p.stem for p in (grid_dir / "video").glob("*.mp4"))


def held_out_ids(grid_dir: Path = GRID_DIR) -> list[str]:
    return all_ids(grid_dir)[::10]


def train_ids(grid_dir: Path = GRID_DIR) -> list[str]:
    held = set(held_out_ids(grid_dir))
    return [i for i in all_ids(grid_dir) if i not in held]


def manifest_transcripts(grid_dir: Path = GRID_DIR) -> dict[str, str]:
    """Every clip's transcript from the corpus manifest, by id."""
    out = {}
    with (grid_dir / "manifest.tsv").open(encoding="utf-8") as handle:
        next(handle)
        for line in handle:
            fields = line.rstrip("\n").split("\t")
            out[fields[0]] = fields[3]
    return out
