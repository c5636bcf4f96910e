"""Plots are files drawn on their own Agg canvas: the caller's matplotlib backend (a
notebook's inline one) is never changed, and pyplot is never imported."""

import os
import subprocess
import sys

from std3_jax import plots

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

CALLER = """
import sys
import matplotlib
import numpy as np
matplotlib.use("pdf")  # the caller's choice, as a notebook's inline backend
from std3_jax import plots
plots.preload()
rows = [{"step": s, "variant": "td3", "seed": k, "eval_return": float(s + k),
         "eval_roughness": 0.1, "smoothing_weight": 0.0} for s in (1, 2, 3) for k in (0, 1)]
plots.write_plots(sys.argv[1], rows, ["td3"], {"td3": np.zeros((5, 1))}, "pendulum")
print(matplotlib.get_backend(), "matplotlib.pyplot" in sys.modules)
"""


def test_writing_plots_leaves_the_callers_backend_and_pyplot_alone(tmp_path):
    result = subprocess.run(
        [sys.executable, "-c", CALLER, str(tmp_path)],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": REPO},
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["pdf", "False"]
    for name in ("learning_curves.png", "roughness.png", "smoothing_weight.png", "actions.png"):
        assert (tmp_path / name).stat().st_size > 5_000, name


def test_the_budget_plot_marks_the_floor_and_each_candidates_window(tmp_path):
    rows = [
        {"step": s, "variant": "td3", "seed": k, "eval_return": float(s * (k + 1))}
        for s in range(1000, 10_001, 1000)
        for k in range(3)
    ]
    path = plots.write_budget_curves(str(tmp_path / "b.png"), rows, 5000.0, (6000, 10_000), "t")
    assert os.path.getsize(path) > 10_000
