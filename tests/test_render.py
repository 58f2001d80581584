"""Rendering: the picture against the geometry the physics uses (pole pivot and tip, cart
position, force direction), mirror symmetry, batch against a loop of single renders,
compiles, and GIF / MP4 files read back with libraries other than the writer's path."""

import math
import warnings

import imageio.v3 as iio
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import seeding
from PIL import Image

import rlcart
from rlcart.adapters.render import (
    BACKGROUND,
    CART,
    FORCE,
    POLE,
    _draw_frames,
    camera,
    frame_label,
    render,
    save_video,
    video_fps,
)

W, H = 240, 160  # geometry tests
VW, VH = 120, 80  # video tests
TASKS = ("balance", "cartpole_v1", "swingup")


def _params(task):
    return rlcart.make(task)[1]


def _state(x, theta, time=None):
    x, theta = jnp.asarray(x, jnp.float32), jnp.asarray(theta, jnp.float32)
    if time is None:
        return rlcart.CartPoleState(x, jnp.zeros_like(x), theta, jnp.zeros_like(theta))
    zero = jnp.zeros_like(x)
    return rlcart.CartPoleEnvState(x, zero, theta, jnp.zeros_like(theta), jnp.asarray(time))


def _colour_at(image, row, col):
    return tuple(int(v) for v in image[row, col])


def _pivot_and_tip(cam, params, x, theta):
    """World (x, y) of the pivot and the tip: the physics' convention, written out here."""
    pivot = np.array([x, cam.cart_height])
    return pivot, pivot + 2 * params.pole_half_length * np.array([np.sin(theta), np.cos(theta)])


@pytest.mark.parametrize("task", TASKS)
def test_camera_frames_the_track_and_every_pole_angle(task):
    params = _params(task)
    cam = camera(params, W, H)
    assert cam.to_pixel(0.0, 0.0)[0] == W / 2
    for x in (-params.x_limit, params.x_limit):
        for theta in np.linspace(0, 2 * np.pi, 17):
            for point in _pivot_and_tip(cam, params, x, theta):
                row, col = cam.pixel_index(*point)
                assert 0 <= row < H and 0 <= col < W, (x, theta, point)


@pytest.mark.parametrize("task", TASKS)
def test_pole_tip_pixel_is_pole_colour_and_beyond_it_is_not(task):
    params = _params(task)
    cam = camera(params, W, H)
    for x, theta in ((0.0, 0.0), (1.0, 0.3), (-1.5, -1.0), (0.5, 2.0), (-0.5, math.pi)):
        image = render(params, _state(x, theta), width=W, height=H)
        pivot, tip = _pivot_and_tip(cam, params, x, theta)
        direction = (tip - pivot) / np.linalg.norm(tip - pivot)
        beyond = tip + direction * (cam.pole_radius + 2.0) / cam.scale
        assert _colour_at(image, *cam.pixel_index(*tip)) == POLE, (x, theta)
        assert _colour_at(image, *cam.pixel_index(*(pivot + tip) / 2)) == POLE, (x, theta)
        assert _colour_at(image, *cam.pixel_index(*beyond)) != POLE, (x, theta)


def test_cart_is_drawn_at_its_x():
    params = _params("cartpole_v1")
    cam = camera(params, W, H)
    for x in (-2.4, -1.0, 0.0, 0.7, 2.4):
        image = render(params, _state(x, 0.0), width=W, height=H)
        row, col = cam.pixel_index(x, cam.cart_height / 2)
        assert _colour_at(image, row, col) == CART, x
        cart_cols = np.flatnonzero(np.all(image[row] == CART, axis=-1))
        np.testing.assert_allclose(cart_cols.mean() + 0.5, W / 2 + cam.scale * x, atol=1.0)
        assert cart_cols.size == pytest.approx(cam.scale * cam.cart_width, abs=1.5)


def test_pole_lean_mirrors_and_positive_theta_leans_right():
    params = _params("balance")
    right = render(params, _state(0.0, 0.3), width=W, height=H)
    left = render(params, _state(0.0, -0.3), width=W, height=H)
    np.testing.assert_array_equal(right[:, ::-1], left)
    pole_cols = np.nonzero(np.all(right == POLE, axis=-1))[1]
    assert np.mean(pole_cols + 0.5 > W / 2) > 0.9


def test_shapes_dtype_and_batch_equals_loop_of_single_renders():
    params = _params("swingup")
    rng = seeding.rng(0)
    x, theta = rng.uniform(-3, 3, (3, 2)), rng.uniform(-4, 4, (3, 2))
    force, time = rng.uniform(-1000, 1000, (3, 2)), rng.integers(0, 240, (3, 2))
    frames = render(params, _state(x, theta, time), force=force, width=W, height=H)
    assert frames.shape == (3, 2, H, W, 3) and frames.dtype == np.uint8
    for i, j in np.ndindex(3, 2):
        single = render(
            params, _state(x[i, j], theta[i, j], time[i, j]), force=force[i, j], width=W, height=H
        )
        assert single.shape == (H, W, 3) and single.dtype == np.uint8
        np.testing.assert_array_equal(frames[i, j], single)
    assert render(params, _state(x[0], theta[0]), width=W, height=H).shape == (2, H, W, 3)
    assert render(params, _state(x[:0, 0], theta[:0, 0]), width=W, height=H).shape == (
        0,
        H,
        W,
        3,
    )


def test_per_env_params_draw_each_pole_at_its_length():
    params = _params("cartpole_v1").replace(pole_half_length=jnp.asarray([0.5, 1.0]))
    cam = camera(params, W, H)
    frames = render(params, _state([0.0, 0.0], [0.4, 0.4]), width=W, height=H)
    for frame, half_length in zip(frames, (0.5, 1.0), strict=True):
        _, tip = _pivot_and_tip(cam, params.replace(pole_half_length=half_length), 0.0, 0.4)
        assert _colour_at(frame, *cam.pixel_index(*tip)) == POLE


def _force_cols(image):
    return np.nonzero(np.all(image == FORCE, axis=-1))[1]


def test_force_arrow_side_length_and_absence():
    params = _params("balance")
    cam = camera(params, W, H)
    x = 0.5
    left_edge, right_edge = (W / 2 + cam.scale * (x + s * cam.cart_width / 2) for s in (-1, 1))
    for force in (params.force_max, 0.5 * params.force_max):
        push = _force_cols(render(params, _state(x, 0.0), force=force, width=W, height=H))
        pull = _force_cols(render(params, _state(x, 0.0), force=-force, width=W, height=H))
        assert push.size and np.all(push + 0.5 >= right_edge)
        assert pull.size and np.all(pull + 0.5 <= left_edge)
        length = cam.scale * cam.arrow_max * force / params.force_max
        assert push.max() + 1 - right_edge == pytest.approx(length, abs=1.5)
        assert right_edge - left_edge > 0 and left_edge - pull.min() == pytest.approx(
            length, abs=1.5
        )
    for force in (0.0, None):
        image = render(params, _state(x, 0.0), force=force, width=W, height=H)
        assert _force_cols(image).size == 0


def test_label_shows_step_time_and_force():
    params = _params("balance")
    assert frame_label(12, 0.01, 5.0) == "step 12  t = 0.12 s  F = +5.0 N"
    assert frame_label(3, 0.5) == "step 3  t = 1.50 s"
    plain = render(params, _state(0.0, 0.0), width=W, height=H)
    from_state = render(params, _state(0.0, 0.0, time=7), width=W, height=H)
    given = render(params, _state(0.0, 0.0), time=7, width=W, height=H)
    np.testing.assert_array_equal(from_state, given)
    strip = (slice(0, H // 8), slice(0, W // 3))  # the top-left corner, clear of the pole
    assert np.all(plain[strip] == BACKGROUND)
    assert np.any(given[strip].max(axis=-1) < 128)  # dark text, anti-aliased
    later = render(params, _state(0.0, 0.0), time=8, width=W, height=H)
    assert np.any(later[strip] != given[strip])


def test_new_states_and_params_do_not_recompile():
    render(_params("balance"), _state(0.0, 0.0), width=W, height=H)
    render(_params("balance"), _state(np.zeros(3), np.zeros(3)), width=W, height=H)
    compiled = _draw_frames._cache_size()
    for task in TASKS:
        render(_params(task), _state(1.0, 2.0), force=3.0, width=W, height=H)
        render(_params(task), _state(np.ones(40), np.ones(40)), width=W, height=H)
    assert _draw_frames._cache_size() == compiled


@pytest.fixture(scope="module")
def clip():
    """A short swing-up clip [6, VH, VW, 3] with a label on every frame (all distinct)."""
    params = _params("swingup")
    theta = np.linspace(math.pi, 0.0, 6)
    state = _state(np.linspace(-1, 1, 6), theta, time=np.arange(6))
    return render(params, state, force=np.linspace(-500, 500, 6), width=VW, height=VH)


def _gif_durations(path):
    with Image.open(path) as gif:
        durations = []
        for i in range(gif.n_frames):
            gif.seek(i)
            durations.append(gif.info["duration"])
    return durations


def test_gif_reads_back_with_frames_and_delays(clip, tmp_path):
    path = save_video(clip, tmp_path / "clip.gif", fps=25)
    assert path == tmp_path / "clip.gif"
    assert _gif_durations(path) == [40] * 6
    np.testing.assert_array_equal(iio.imread(path, index=None)[..., :3], clip)
    # 30 fps is 33.3 ms a frame: single delays are off by < 10 ms, the whole clip by < 10 ms.
    durations = _gif_durations(save_video(clip, tmp_path / "clip30.gif", fps=30))
    assert len(durations) == 6 and all(abs(d - 1000 / 30) < 10 for d in durations)
    assert abs(sum(durations) - 6000 / 30) < 10


def test_gif_above_50_fps_warns(clip, tmp_path):
    with pytest.warns(UserWarning, match="browsers"):
        save_video(clip, tmp_path / "fast.gif", fps=video_fps(_params("balance")))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        save_video(clip, tmp_path / "ok.gif", fps=50)


# Reading starts ffmpeg with fork + exec, which JAX warns about; the child execs at once.
@pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning")
def test_mp4_reads_back_with_frames_and_fps(clip, tmp_path):
    path = save_video(clip, tmp_path / "clip.mp4", fps=30)
    frames = iio.imread(path, plugin="FFMPEG")
    assert frames.shape == clip.shape
    assert iio.immeta(path, plugin="FFMPEG")["fps"] == pytest.approx(30)
    odd = save_video(clip[:, :-1, :-1], tmp_path / "odd.mp4", fps=30)
    assert iio.imread(odd, plugin="FFMPEG").shape == clip.shape  # padded to even


def test_video_fps_is_real_time():
    assert video_fps(_params("balance")) == pytest.approx(100)
    assert video_fps(_params("swingup")) == pytest.approx(60)
    assert video_fps(_params("cartpole_v1")) == pytest.approx(50)
    with pytest.raises(ValueError, match="params.dt"):
        video_fps(_params("balance").replace(dt=jnp.asarray([0.01, 0.02])))


def test_bad_input_raises_clear_errors(clip, tmp_path):
    with pytest.raises(ValueError, match=r"clip\.avi.*\.gif, \.mp4"):
        save_video(clip, tmp_path / "clip.avi", fps=30)
    with pytest.raises(ValueError, match=r"uint8 array \[T, H, W, 3\].*float"):
        save_video(clip / 255.0, tmp_path / "clip.gif", fps=30)
    with pytest.raises(ValueError, match=r"\[T, H, W, 3\]"):
        save_video(clip[0], tmp_path / "clip.gif", fps=30)
    with pytest.raises(ValueError, match="fps=0"):
        save_video(clip, tmp_path / "clip.gif", fps=0)
    params = _params("balance")
    with pytest.raises(ValueError, match="width=4"):
        render(params, _state(0.0, 0.0), width=4)
    with pytest.raises(ValueError, match="state.theta has shape"):
        render(params, _state(np.zeros(3), np.zeros(4)))
    with pytest.raises(ValueError, match=r"force has shape \(4,\).*\(3,\)"):
        render(params, _state(np.zeros(3), np.zeros(3)), force=np.zeros(4))
    with pytest.raises(ValueError, match="integer step counts"):
        render(params, _state(0.0, 0.0), time=1.5)


# --- the double pendulum ------------------------------------------------------------------


def _double_points(cam, params, x, theta1, theta2):
    """World (x, y) of the pivot, the hinge between the poles and pole 2's tip (MuJoCo's
    convention: theta2 is relative to pole 1, both 0 upright, > 0 leaning to +x)."""
    pivot = np.array([x, cam.cart_height])
    hinge = pivot + params.pole1_length * np.array([np.sin(theta1), np.cos(theta1)])
    phi = theta1 + theta2
    return pivot, hinge, hinge + params.tip_length * np.array([np.sin(phi), np.cos(phi)])


def _double_state(x, theta1, theta2):
    q = jnp.stack(jnp.broadcast_arrays(*map(jnp.asarray, (x, theta1, theta2))), -1)
    return rlcart.systems.double_pendulum.DoublePendulumState.at(q, jnp.zeros_like(q))


def test_double_pendulum_geometry():
    params = _params("inverted_double_pendulum_v5")
    cam = camera(params, W, H)
    for x in (-params.x_limit, params.x_limit):  # the whole pendulum is in the picture
        for t1 in np.linspace(0, 2 * np.pi, 9):
            for t2 in np.linspace(0, 2 * np.pi, 9):
                for point in _double_points(cam, params, x, t1, t2):
                    row, col = cam.pixel_index(*point)
                    assert 0 <= row < H and 0 <= col < W, (x, t1, t2, point)
    for x, t1, t2 in ((0.0, 0.0, 0.0), (0.5, 0.3, -0.8), (-0.7, -1.0, 2.0), (0.2, math.pi, 0.5)):
        image = render(params, _double_state(x, t1, t2), width=W, height=H)
        _, hinge, tip = _double_points(cam, params, x, t1, t2)
        direction = (tip - hinge) / np.linalg.norm(tip - hinge)
        beyond = tip + direction * (cam.pole_radius + 2.0) / cam.scale
        assert _colour_at(image, *cam.pixel_index(*tip)) == POLE, (x, t1, t2)
        assert _colour_at(image, *cam.pixel_index(*(hinge + tip) / 2)) == POLE, (x, t1, t2)
        assert _colour_at(image, *cam.pixel_index(*beyond)) != POLE, (x, t1, t2)
    right = render(params, _double_state(0.0, 0.3, 0.4), width=W, height=H)
    left = render(params, _double_state(0.0, -0.3, -0.4), width=W, height=H)
    np.testing.assert_array_equal(right[:, ::-1], left)


def test_double_pendulum_episode_renders_as_a_batch():
    venv, params = rlcart.make_vec("inverted_double_pendulum_v5", 3)
    _, state = venv.reset(seeding.key(0), params)
    frames = render(params, state.env, force=jnp.array([0.0, 250.0, -500.0]), width=VW, height=VH)
    assert frames.shape == (3, VH, VW, 3) and frames.dtype == np.uint8
    single = render(
        params, jax.tree.map(lambda leaf: leaf[1], state.env), force=250.0, width=VW, height=VH
    )
    np.testing.assert_array_equal(frames[1], single)
    assert np.any(np.all(frames[2] == FORCE, axis=-1))
    with pytest.raises(ValueError, match=r"state.q has shape \(3, 2\); expected \[\.\.\., 3\]"):
        render(
            params,
            rlcart.systems.double_pendulum.DoublePendulumState.at(
                jnp.zeros((3, 2)), jnp.zeros((3, 2))
            ),
        )
