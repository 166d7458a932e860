"""The documents' code blocks that a reader copies first are run as written: the task page's
"score your own policy" recipe and the README's quick start and simulator snippets."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def python_blocks(path: Path, section: str | None = None) -> list[str]:
    """The ```python blocks of a Markdown file, or of one ``## `` section of it."""
    text = path.read_text(encoding="utf-8")
    if section is not None:
        parts = re.split(r"(?m)^(?=## )", text)
        text = next(p for p in parts if p.startswith(f"## {section}\n"))
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


def run(code: str, tmp_path: Path, monkeypatch) -> str:
    """Execute ``code`` in a fresh namespace inside ``tmp_path``; its standard output."""
    monkeypatch.chdir(tmp_path)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, "<docs>", "exec"), {"__name__": "__docs__"})
    return out.getvalue()


def test_score_your_own_policy_is_first_and_runs(tmp_path: Path, monkeypatch):
    from crash_env_train import reference

    page = ROOT / "docs" / "tasks.md"
    headings = re.findall(r"(?m)^## (.*)$", page.read_text(encoding="utf-8"))
    assert headings[0] == "Score your own policy"
    assert headings.index("Training and evaluating on a task") < headings.index("The oracle")
    (code,) = python_blocks(page, "Score your own policy")
    printed = run(code, tmp_path, monkeypatch).strip()
    data = reference.load()
    passive = data["tasks"]["crash_env/Damping1v1-v0"]["controllers"]["passive"]["mean_g"]
    want = (f"Damping1v1-v0: mean peak {passive:.3f} g, normalised score 0.000 against reference data "
            f"version {data['version']}")
    assert printed == want
    assert f"it prints `{want[:30]}" in page.read_text(encoding="utf-8").replace("\n", " ")


def test_readme_quick_start_episode_and_simulator_run(tmp_path: Path, monkeypatch):
    blocks = python_blocks(ROOT / "README.md")
    episode = next(b for b in blocks if "action_space.sample()" in b)
    simulator = next(b for b in blocks if "crash_env.simulate(" in b)
    assert run(episode, tmp_path, monkeypatch).strip()
    assert "import crash_env" in simulator
    assert run(simulator, tmp_path, monkeypatch).strip()
    assert (tmp_path / "seed-2v2.png").stat().st_size > 0


@pytest.mark.parametrize("page", ["README.md", "docs/index.md"])
def test_glossary_is_linked(page: str):
    assert "glossary.md" in (ROOT / page).read_text(encoding="utf-8")


@pytest.mark.parametrize("term", ["IPOP", "Davis resistance", "Draft gear", "Bouc–Wen", "HHT-α",
                                  "Lankarani–Nikravesh", "CMA-ES", "Rayleigh damping", "LuGre", "EN 15227"])
def test_glossary_defines(term: str):
    assert re.search(rf"(?m)^\*\*{re.escape(term)}", (ROOT / "docs" / "glossary.md").read_text(encoding="utf-8"))
