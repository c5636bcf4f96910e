"""Rendering: a PNG of a state, a GIF of an episode, the reference plot (Fig. 2)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("PIL")

from std3_jax_envs.highway import make_driving, make_overtaking  # noqa: E402
from std3_jax_envs.highway.render import (  # noqa: E402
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
    assert (tmp_path / "frame.png").stat().st_size > 1000
    n = render_episode_gif(env, episode, tmp_path / "episode.gif", every=10)
    assert n == 3
    from PIL import Image

    with Image.open(tmp_path / "episode.gif") as gif:
        assert gif.n_frames == 3


def test_window_frames_the_agent_and_none_frames_every_vehicle(overtaking_episode):
    env, episode, _ = overtaking_episode
    frame = jax.tree.map(lambda x: x[-1], episode)
    x = np.asarray(frame.vehicles.x)[np.asarray(frame.traffic.active)]
    y = np.asarray(frame.vehicles.y)[np.asarray(frame.traffic.active)]
    zoomed = render_state(env, frame, window=50.0).axes[0]
    np.testing.assert_allclose(zoomed.get_xlim(), (x[0] - 50.0, x[0] + 50.0))
    np.testing.assert_allclose(zoomed.get_ylim(), (y[0] - 17.5, y[0] + 17.5))
    whole = render_state(env, frame, window=None).axes[0]
    (x_lo, x_hi), (y_lo, y_hi) = whole.get_xlim(), whole.get_ylim()
    assert np.all((x_lo < x) & (x < x_hi) & (y_lo < y) & (y < y_hi))  # every vehicle shown
    assert x_hi - x_lo > 2 * float(np.max(np.abs(x - x[0])))  # and the road around them
    assert len(whole.patches) == 1 + len(x)  # the road surface, one polygon per vehicle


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
