"""Files a user reads before the code: CITATION.cff (valid CFF 1.2.0, the version Cargo.toml
gives) and the README's install line (the ``[train]`` extra as pyproject.toml lists it); and the
Rust test files, every one of which cargo runs."""

from __future__ import annotations

import re
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]

#: The top-level keys of the Citation File Format 1.2.0 schema.
CFF_KEYS = {"abstract", "authors", "cff-version", "commit", "contact", "date-released", "doi", "identifiers",
            "keywords", "license", "license-url", "message", "preferred-citation", "references", "repository",
            "repository-artifact", "repository-code", "title", "type", "url", "version"}


def cargo_version() -> str:
    text = (ROOT / "Cargo.toml").read_text(encoding="utf-8")
    package = text.split("[package]", 1)[1].split("\n[", 1)[0]
    return re.search(r'(?m)^version\s*=\s*"([^"]+)"', package).group(1)


def test_citation_file_is_cff_1_2_0_with_the_crate_version():
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text(encoding="utf-8"))
    assert cff["cff-version"] == "1.2.0"
    assert set(cff) <= CFF_KEYS, set(cff) - CFF_KEYS
    for key in ("authors", "cff-version", "message", "title"):  # required by the schema
        assert cff[key]
    assert cff["authors"] == [{"name": "crash_env developers"}]
    assert cff.get("type", "software") in ("software", "dataset")
    assert isinstance(cff["version"], str) and cff["version"] == cargo_version()
    assert all(isinstance(k, str) for k in cff.get("keywords", []))
    assert cff["license"] == "MIT" and "MIT" in (ROOT / "LICENSE").read_text(encoding="utf-8").splitlines()[0]


def _names(requirements: list[str]) -> set[str]:
    return {re.split(r"[\s\[<>=!~;]", r, maxsplit=1)[0].lower().replace("_", "-") for r in requirements}


def test_readme_lists_the_train_extra_as_pyproject_has_it():
    text = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    block = re.search(r"(?ms)^\[project\.optional-dependencies\]\n(.*?)(?=^\[)", text).group(1)
    train = re.search(r'(?m)^train\s*=\s*\[(.*?)\]', block).group(1)
    extra = _names(re.findall(r'"([^"]+)"', train))
    line = next(ln for ln in (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
                if 'pip install ".[train]"' in ln)
    listed = line.split(":", 1)[1]
    listed = re.sub(r"\([^)]*\)", "", listed)  # "(PyTorch)" explains, it is not a requirement
    assert _names([w.strip() for w in listed.split(",") if w.strip()]) == extra


def test_every_rust_test_file_is_built():
    """Cargo.toml lists the test targets (autotests off): each ``tests/*.rs`` is a target's path or
    a module of ``tests/integration.rs``, so that no test file is silently left out."""
    text = (ROOT / "Cargo.toml").read_text(encoding="utf-8")
    assert re.search(r"(?m)^autotests\s*=\s*false", text)
    targets = set(re.findall(r'(?m)^path\s*=\s*"tests/([^"/]+)\.rs"', text))
    modules = set(re.findall(r"(?m)^mod (\w+);", (ROOT / "tests" / "integration.rs").read_text(encoding="utf-8")))
    files = {p.stem for p in (ROOT / "tests").glob("*.rs")}
    assert {"integration", "alloc_count"} <= targets
    assert files == targets | (modules - {"common"}), files ^ (targets | modules)
