"""Rendering: a PNG of a state, a GIF of an episode, the reference plot (Fig. 2)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("PIL")

from envs.highway import make_driving, make_overtaking  # noqa: E402
from envs.highway.render import (  # noqa: E402
    plot_references,
    render_episode_gif,
    render_overview,
    render_state,
)


def _episode(env, n: int):
    def body(s, _):
        s = env.step(s, jnp.array([1.0, 0.0]))
        return s, (s.pipeline_state, s.info["executed_action"])

    run = jax.jit(lambda k: jax.lax.scan(body, env.reset(k), None, length=n)[1])
    return run(jax.random.PRNGKey(0))


@pytest.fixture(scope="module")
def overtaking_episode():
    env = make_overtaking()
    return env, *_episode(env, 30)


def test_render_state_png_and_gif(tmp_path, overtaking_episode):
    env, episode, actions = overtaking_episode
    frame = jax.tree.map(lambda x: x[-1], episode)
    render_state(env, frame, tmp_path / "frame.png")
    render_state(env, frame, tmp_path / "whole.png", window=None)
    assert (tmp_path / "frame.png").stat().st_size > 1000
    n = render_episode_gif(env, episode, tmp_path / "episode.gif", every=10)
    assert n == 3
    from PIL import Image

    with Image.open(tmp_path / "episode.gif") as gif:
        assert gif.n_frames == 3


def test_reference_plot(tmp_path, overtaking_episode):
    env, _, actions = overtaking_episode
    fig = plot_references(
        [np.asarray(actions), -np.asarray(actions)],
        env,
        tmp_path / "ref.png",
        labels=["TD3", "STD3"],
    )
    ax_d, ax_v = fig.axes
    d_line = ax_d.get_lines()[0].get_ydata()
    np.testing.assert_allclose(d_line, 0.5 * (np.asarray(actions)[:, 1] + 1) * 8.0, rtol=1e-6)
    assert ax_v.get_lines()[0].get_ydata().max() <= 30.0 + 1e-6
    assert (tmp_path / "ref.png").exists()


def test_overview_of_the_circuit(tmp_path):
    env = make_driving(n_traffic=6)
    state = jax.jit(env.reset)(jax.random.PRNGKey(1))
    render_overview(env, state.pipeline_state, tmp_path / "overview.png")
    assert (tmp_path / "overview.png").stat().st_size > 1000
