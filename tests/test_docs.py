"""The documentation: the README's contract, the site's strict build, and every Python
example in the README and the docs pages, run as written."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = sorted((ROOT / "docs").rglob("*.md")) + [ROOT / "README.md"]
_BLOCK = re.compile(r"^```python\n(.*?)^```", re.S | re.M)


def _python_blocks() -> list:
    out = []
    for page in PAGES:
        text = page.read_text(encoding="utf-8")
        for m in _BLOCK.finditer(text):
            line = text.count("\n", 0, m.start()) + 1
            out.append(pytest.param(m.group(1), id=f"{page.relative_to(ROOT)}:{line}"))
    return out


def test_readme_starts_with_the_two_commands_and_stays_short():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    lines = text.splitlines()
    assert len(lines) <= 150, f"README.md has {len(lines)} lines (at most 150)"
    first = re.search(r"```bash\n(.*?)```", text, re.S)
    assert first is not None and first.start() < text.index("\n## ")
    commands = first.group(1).strip().splitlines()
    assert commands == ['pip install -e ".[test]" && flatmpc paper --out results/paper',
                        "python -m pytest"]
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert re.search(r"^python3? -m pytest\s*$", ci, re.M), ".ci/run must run the README's test command"


def _written_by_a_script(page: Path) -> bool:
    """A results page a command wrote (its header says which), or a page that only
    includes one."""
    head = page.read_text(encoding="utf-8")[:2000]
    return "Written by `" in head or "written by flatmpc" in head or head.startswith("--8<--")


def test_readme_and_pages_carry_no_dates():
    pages = [p for p in PAGES if not _written_by_a_script(p)]
    assert len(pages) > 20
    dated = [f"{p.relative_to(ROOT)}:{i}" for p in pages
             for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
             if re.search(r"\b20\d\d-\d\d-\d\d\b|\bsession\b", line)]
    assert not dated, f"dates belong in CHANGELOG.md and the results pages' headers: {dated}"


@pytest.mark.slow
def test_the_docs_site_builds_strictly(tmp_path):
    pytest.importorskip("mkdocs", reason="the docs extra is not installed")
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1", "DISABLE_MKDOCS_2_WARNING": "true"}
    r = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir",
                        str(tmp_path / "site")], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    site = tmp_path / "site"
    cli = (site / "reference" / "cli" / "index.html").read_text(encoding="utf-8")
    for command in ("flatmpc paper", "flatmpc simulate", "flatmpc sweep", "flatmpc codegen"):
        assert command in cli
    assert "--qp-solver" in cli
    keys = (site / "reference" / "scenario-keys" / "index.html").read_text(encoding="utf-8")
    for key in ("qp_solver", "wind_from_deg", "bank_rate", "profile", "detours"):
        assert f"<code>{key}</code>" in keys
    api = (site / "reference" / "api" / "index.html").read_text(encoding="utf-8")
    assert "make_controller" in api and "Parameters" in api


@pytest.mark.slow
@pytest.mark.parametrize("code", _python_blocks())
def test_python_examples_run(code, tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    monkeypatch.chdir(ROOT)
    try:
        exec(compile(code, "<example>", "exec"), {"__name__": "__example__"})
    finally:
        plt.close("all")
