"""The README's Python API snippet runs as written in a fresh process (on a tiny budget
and a run directory trained here)."""

import os
import re
import subprocess
import sys

from benchmarks._common import subprocess_env
from std3_jax import experiment
from std3_jax.config import TrainConfig

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BUDGET = "total_steps=15_000, warmup_steps=5_000, eval_every=1_000"


def _python_api_snippet() -> str:
    with open(os.path.join(REPO, "README.md")) as f:
        readme = f.read()
    section = readme.split("## Python API", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_readme_python_api_snippet_runs(tmp_path):
    snippet = _python_api_snippet()
    assert BUDGET in snippet and '"runs/pendulum"' in snippet  # what is replaced below
    run = str(tmp_path / "pendulum")
    tiny = dict(batch_size=16, buffer_size=600, actor_hidden=(8,), critic_hidden=(8,))
    config = TrainConfig(total_steps=600, warmup_steps=500, eval_every=100, **tiny)
    experiment.run(
        experiment.prepare(config, "td3,std3_c_lin", 1, run), progress=False, make_plots=False
    )
    code = snippet.replace(
        BUDGET,
        "total_steps=600, warmup_steps=500, eval_every=100, eval_episodes=1, batch_size=16,"
        " buffer_size=600, actor_hidden=(8,), critic_hidden=(8,)",
    ).replace('"runs/pendulum"', repr(run))
    result = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env=subprocess_env(PYTHONPATH=REPO),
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


def test_every_other_readme_python_block_runs_as_written(tmp_path):
    """Each block of README.md and docs/ in a fresh process in an empty directory (the files
    it writes land there); the highway batch of 1024 envs is cut to 8 to keep it fast."""
    api = _python_api_snippet()
    blocks = [b for b in _python_blocks() if b != api]
    assert len(blocks) >= 3, "the gymnasium and highway blocks"
    # The run directory the gymnasium block opens, at a tiny budget.
    tiny = dict(batch_size=16, buffer_size=600, actor_hidden=(8,), critic_hidden=(8,))
    config = TrainConfig(total_steps=600, warmup_steps=500, eval_every=100, **tiny)
    run = str(tmp_path / "runs" / "pendulum")
    experiment.run(
        experiment.prepare(config, "td3,std3_c_lin", 1, run), progress=False, make_plots=False
    )
    outputs = []
    for block in blocks:
        code = block.replace("1024", "8")
        result = subprocess.run(
            [sys.executable, "-c", code],
            capture_output=True,
            text=True,
            cwd=tmp_path,
            env=subprocess_env(PYTHONPATH=REPO, MPLBACKEND="Agg"),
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
