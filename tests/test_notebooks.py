"""The notebooks in `notebooks/` run top to bottom in a fresh Jupyter kernel.

Each notebook's cell tagged `parameters` sets its budget; as papermill does, a cell injected
after it sets the smaller budget below, so the suite runs all four in a couple of minutes.
The notebooks are committed without outputs.
"""

from __future__ import annotations

import os

import nbclient  # the dev extra installs both: a missing one fails rather than skips
import nbformat
import pytest
from _suite import COMPILE_CACHE, at_xla_default_level

NOTEBOOKS = os.path.join(os.path.dirname(__file__), "..", "notebooks")
SMALL_BUDGETS = {
    "01_quickstart.ipynb": "TOTAL_STEPS, WARMUP_STEPS, EVAL_EVERY, SEEDS = 2_000, 500, 500, 2",
    "02_schedules.ipynb": "TOTAL_STEPS, WARMUP_STEPS, EVAL_EVERY, SEEDS = 2_000, 500, 250, 1",
    "03_highway.ipynb": "EPISODES = 2",
    "04_sweeps.ipynb": (
        "TOTAL_STEPS, WARMUP_STEPS, EVAL_EVERY, SEEDS = 2_000, 500, 500, 1\nWEIGHTS = [0.1, 10.0]"
    ),
    "05_your_agent.ipynb": "TOTAL_STEPS, WARMUP_STEPS = 1_000, 500",
}


# The figures each notebook shows inline (plt.show() or display): its cells that draw one.
FIGURES = {
    "01_quickstart.ipynb": 2,
    "02_schedules.ipynb": 3,
    "03_highway.ipynb": 2,
    "04_sweeps.ipynb": 1,
    "05_your_agent.ipynb": 1,
}


def read(name: str):
    return nbformat.read(os.path.join(NOTEBOOKS, name), as_version=4)


def is_parameters(cell) -> bool:
    return "parameters" in cell.metadata.get("tags", [])


def test_every_notebook_has_a_small_budget():
    assert sorted(n for n in os.listdir(NOTEBOOKS) if n.endswith(".ipynb")) == sorted(SMALL_BUDGETS)


@pytest.mark.parametrize("name", sorted(SMALL_BUDGETS))
def test_notebook_is_committed_without_outputs(name):
    book = read(name)
    nbformat.validate(book)
    tagged = [c for c in book.cells if is_parameters(c)]
    assert len(tagged) == 1, "exactly one cell tagged `parameters` sets the budget"
    for cell in book.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, "strip the outputs"


@pytest.mark.e2e
@pytest.mark.parametrize("name", sorted(SMALL_BUDGETS))
def test_notebook_runs_top_to_bottom(name, tmp_path):
    book = read(name)
    index = next(i for i, c in enumerate(book.cells) if is_parameters(c))
    injected = nbformat.v4.new_code_cell(SMALL_BUDGETS[name])
    injected.metadata["tags"] = ["injected-parameters"]
    book.cells.insert(index + 1, injected)
    # The kernel is a fresh process (no device count forced, matplotlib's inline backend),
    # working in tmp_path: the notebook's relative run directory lands there. It compiles
    # into the suite's cache (a notebook sets none of its own), at XLA's default level: the
    # notebooks train for longer than the suite's tiny runs, where level 0's code is slower
    # than its compile is quicker.
    client = nbclient.NotebookClient(
        book, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    )
    xla_flags = at_xla_default_level(os.environ.get("XLA_FLAGS"))
    client.execute(
        env={**os.environ, "JAX_COMPILATION_CACHE_DIR": COMPILE_CACHE, "XLA_FLAGS": xla_flags}
    )
    if any("RUN_DIR" in c.source for c in book.cells):  # 05 trains its own agent: no run dir
        assert (tmp_path / "runs").is_dir()
    images = [
        out
        for cell in book.cells
        if cell.cell_type == "code"
        for out in cell.outputs
        if "image/png" in out.get("data", {})
    ]
    if name in FIGURES:  # training left the kernel's inline backend alone: its figures show
        assert len(images) >= FIGURES[name], f"{name}: {len(images)} figures shown"
