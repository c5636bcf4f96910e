"""The README's Python API snippet runs as written in a fresh process (on a tiny budget
and a run directory trained here), and so does every other Python block of the docs; every
relative link and named file of the docs exists."""

import os
import re
import shutil
import subprocess
import sys

import pytest
from _suite import COMPILE_CACHE, TINY, TINY_BUDGET, suite_xla_flags

from benchmarks._common import subprocess_env
from std3_jax import experiment

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BUDGET = "total_steps=15_000, warmup_steps=5_000, eval_every=1_000"


def _python_api_snippet() -> str:
    with open(os.path.join(REPO, "README.md")) as f:
        readme = f.read()
    section = readme.split("## Python API", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


# The snippets' processes compile into the suite's cache (they set none of their own), at the
# suite's optimisation level.
SNIPPET_ENV = dict(
    PYTHONPATH=REPO, JAX_COMPILATION_CACHE_DIR=COMPILE_CACHE, XLA_FLAGS=suite_xla_flags(None)
)


@pytest.fixture(scope="module")
def pendulum_run(tmp_path_factory) -> str:
    """The run directory the snippets open ("runs/pendulum"), at the suite's tiny budget."""
    run = str(tmp_path_factory.mktemp("readme") / "pendulum")
    experiment.run(
        experiment.prepare(TINY, "td3,std3_c_lin", 1, run), progress=False, make_plots=False
    )
    return run


@pytest.mark.e2e
def test_readme_python_api_snippet_runs(pendulum_run):
    snippet = _python_api_snippet()
    assert BUDGET in snippet and '"runs/pendulum"' in snippet  # what is replaced below
    tiny = ", ".join(f"{key}={value!r}" for key, value in TINY_BUDGET.items())
    code = snippet.replace(BUDGET, tiny).replace('"runs/pendulum"', repr(pendulum_run))
    result = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env=subprocess_env(**SNIPPET_ENV),
        timeout=600,
    )
    assert result.returncode == 0, result.stderr


def _documents() -> list[str]:
    """README.md and every page of docs/ (and the other top-level pages a user reads)."""
    pages = ["README.md", "CONTRIBUTING.md", "CHANGELOG.md"]
    pages += sorted(os.path.join("docs", n) for n in os.listdir(os.path.join(REPO, "docs")))
    return [p for p in pages if p.endswith(".md")]


def _python_blocks() -> list[str]:
    blocks = []
    for page in _documents():
        with open(os.path.join(REPO, page)) as f:
            blocks += re.findall(r"```python\n(.*?)```", f.read(), re.S)
    return blocks


@pytest.mark.e2e
def test_every_other_readme_python_block_runs_as_written(pendulum_run, tmp_path):
    """Each block of README.md and docs/ in a fresh process in an empty directory (the files
    it writes land there); the highway batch of 1024 envs is cut to 8 to keep it fast."""
    api = _python_api_snippet()
    blocks = [b for b in _python_blocks() if b != api]
    assert len(blocks) >= 3, "the gymnasium and highway blocks"
    # The run directory the gymnasium block opens.
    shutil.copytree(pendulum_run, tmp_path / "runs" / "pendulum")
    outputs = []
    for block in blocks:
        code = block.replace("1024", "8")
        result = subprocess.run(
            [sys.executable, "-c", code],
            capture_output=True,
            text=True,
            cwd=tmp_path,
            env=subprocess_env(**SNIPPET_ENV, MPLBACKEND="Agg"),
            timeout=600,
        )
        assert result.returncode == 0, f"{block}\n{result.stderr[-3000:]}"
        outputs.append(result.stdout)
    assert any("gymnasium Pendulum-v1 return" in out for out in outputs)
    for name in ("frame.png", "episode.gif", "fig2.png"):
        assert (tmp_path / name).stat().st_size > 0, name


def test_every_relative_link_and_named_file_exists():
    """Each [text](target) that is not a URL or an anchor, and each path of the repository
    in backticks, names a file or folder that exists (relative to its page for links, to
    the repository for backticked paths; patterns such as results/SCALE/ENV/ are skipped)."""
    missing = []
    for page in _documents():
        with open(os.path.join(REPO, page)) as f:
            text = f.read()
        folder = os.path.dirname(os.path.join(REPO, page))
        for target in re.findall(r"\]\(([^)\s]+)\)", text):
            if target.startswith(("http://", "https://", "#", "mailto:")):
                continue
            path = os.path.normpath(os.path.join(folder, target.split("#")[0]))
            if not os.path.exists(path):
                missing.append(f"{page}: link {target}")
        for name in re.findall(
            r"`((?:envs|std3_jax|benchmarks|tests|results|docs|notebooks)/[^`\s*{}]+)`", text
        ):
            if re.search(r"[A-Z]{3,}|[\[…]|\.venv", name):  # a pattern (results/SCALE/ENV/)
                continue
            if not os.path.exists(os.path.join(REPO, name.rstrip("/"))):
                missing.append(f"{page}: path {name}")
    assert not missing, "\n".join(missing)
