"""The documentation: README within its limits, links that resolve, docs/environment.md in step
with the env's docstring, and no tracked file pointing outside the repository."""

from __future__ import annotations

import importlib.util
import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"

# [text](target) and ![alt](target); the target ends at whitespace or ")".
LINK = re.compile(r"(!?)\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
HTML_IMG = re.compile(r"<img\b[^>]*\bsrc=[\"']([^\"']+)[\"']", re.I)


def _links(text: str) -> list[tuple[bool, str]]:
    """(is_image, target) for every Markdown link and HTML image outside code blocks."""
    text = re.sub(r"```.*?```", "", text, flags=re.S)
    text = re.sub(r"`[^`\n]*`", "", text)
    out = [(bang == "!", target) for bang, target in LINK.findall(text)]
    out += [(True, src) for src in HTML_IMG.findall(text)]
    return out


def _relative(target: str) -> bool:
    return not re.match(r"^[a-z][a-z0-9+.-]*:", target, re.I) and not target.startswith("#")


def _load_generator():
    spec = importlib.util.spec_from_file_location("gen_environment", DOCS / "gen_environment.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_readme_is_at_most_250_lines():
    n = len(README.read_text(encoding="utf-8").splitlines())
    assert n <= 250, f"README.md has {n} lines; the limit is 250 (move reference material to docs/)"


def test_readme_has_no_relative_images():
    # README.md is also the package's long description, where relative images do not resolve.
    bad = [t for img, t in _links(README.read_text(encoding="utf-8")) if img and _relative(t)]
    assert not bad, f"relative image links in README.md: {bad}"


def test_readme_names_the_two_commands():
    text = README.read_text(encoding="utf-8")
    assert "make train" in text and "make test" in text


@pytest.mark.parametrize("page", [README, *sorted(DOCS.glob("*.md"))], ids=lambda p: p.relative_to(ROOT).as_posix())
def test_relative_links_resolve(page: Path):
    missing = []
    for _, target in _links(page.read_text(encoding="utf-8")):
        if not _relative(target):
            continue
        path = target.split("#", 1)[0]
        if path and not (page.parent / path).exists():
            missing.append(target)
    assert not missing, f"{page.relative_to(ROOT)} links to missing files: {missing}"


def test_environment_page_matches_the_docstring():
    expected = _load_generator().render()
    actual = (DOCS / "environment.md").read_text(encoding="utf-8")
    assert actual == expected, (
        "docs/environment.md is out of date with the docstring of crash_env.envs.TrainCollisionEnv; "
        "run `.venv/bin/python docs/gen_environment.py`"
    )


def _tracked_text_files() -> list[Path]:
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    files = []
    for name in out.decode().split("\0"):
        p = ROOT / name
        if name and p.is_file():
            head = p.read_bytes()[:8192]
            if b"\0" not in head:
                files.append(p)
    return files


def test_no_tracked_file_points_outside_the_repository():
    # Built from pieces so that this file does not match itself.
    needles = ["../" + "shared", "DESIGN" + ".md"]
    hits = []
    for p in _tracked_text_files():
        text = p.read_text(encoding="utf-8", errors="replace")
        for needle in needles:
            for k, line in enumerate(text.splitlines(), 1):
                if needle in line:
                    hits.append(f"{p.relative_to(ROOT)}:{k}: {needle}")
    assert not hits, "references to files outside the repository:\n" + "\n".join(hits)
