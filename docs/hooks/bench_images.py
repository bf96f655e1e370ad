"""MkDocs hook: publish figures that bench scripts write outside docs/ (no copies to drift)."""

from pathlib import Path

from mkdocs.structure.files import File

ROOT = Path(__file__).resolve().parents[2]
# site path -> file the bench script writes
IMAGES = {"curves.png": ROOT / "bench" / "results" / "sac" / "curves.png"}


def on_files(files, config):
    for uri, path in IMAGES.items():
        files.append(File.generated(config, uri, abs_src_path=str(path)))
    return files
