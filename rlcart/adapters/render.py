"""Rendering: RGB frames of cart-pole and double-pendulum states, with no display and no
GPU, and video files.

    frames = render(params, states, force=forces)  # states [T] -> [T, H, W, 3] uint8
    save_video(frames, "episode.mp4", fps=video_fps(params))

World coordinates are metres: x along the track (to the right in the image), y up, the
track's surface at y = 0. The cart is a box `camera.cart_width` wide and
`camera.cart_height` tall standing on the track, centred on the state's x. The pole turns
about the pivot at the top-centre of the cart, (x, cart_height), and its tip is at
pivot + 2 * pole_half_length * (sin(theta), cos(theta)): theta = 0 is upright and
theta > 0 leans to +x. `Camera` maps world to pixel coordinates; `camera(params, ...)`
chooses one that shows the whole track and the pole in every direction, hanging down too.
Each system says what is drawn of it (`System.drawing_sizes` and `drawing_pose`): the
double pendulum (`rlcart.systems.double_pendulum`) is drawn the same way with its
second pole from the first one's tip, at the absolute angle theta1 + theta2 and
`tip_length` long; its slider limit is `x_limit` (none drawn when it is None) and its
force arrow is scaled by the motor's gear.

Shapes are drawn on the pixel grid with jax.numpy, vectorised over frames in chunks of a
fixed size, so each (height, width) compiles twice at most (one frame, and a chunk) whatever
the states, params or trajectory length; only the text label is drawn per frame, with PIL.
"""

from __future__ import annotations

import functools
import math
import operator
import pathlib
import warnings

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from PIL import Image, ImageDraw, ImageFont

from rlcart.systems import Params, system_of

BACKGROUND = (255, 255, 255)
TRACK = (90, 90, 90)
LIMIT = (170, 170, 170)
CART = (40, 40, 40)
POLE = (202, 152, 101)
AXLE = (129, 132, 203)
FORCE = (220, 40, 40)
TEXT = (0, 0, 0)

VIDEO_SUFFIXES = (".gif", ".mp4")

# Frames drawn per compiled call: a fixed size, so a trajectory of any length reuses one
# compiled function (a single frame gets its own, so one state is not drawn 32 times).
_CHUNK = 32
_MIN_SIZE = 16  # pixels; below this the cart and the pole cannot both be seen


@struct.dataclass
class Camera:
    """The world -> pixel mapping of one image, and the sizes of what is drawn.

    Pixel coordinates are continuous: column `c`, row `r` (row 0 at the top); pixel
    `[r, c]` of the image covers [c, c + 1) x [r, r + 1), so its centre is (c + 0.5, r + 0.5).
    Sizes in metres scale with the picture; stroke widths are in pixels.
    """

    width: int = struct.field(pytree_node=False)
    height: int = struct.field(pytree_node=False)
    scale: float  # pixels per metre, the same along x and y
    col0: float  # pixel column of world x = 0
    row0: float  # pixel row of world y = 0 (the track's surface)
    cart_width: float  # metres
    cart_height: float  # metres; the pivot is at the top of the cart
    arrow_max: float  # metres: the force arrow's length when |force| = force_max
    pole_radius: float  # pixels: half the pole's thickness, and its rounded ends
    stroke: float  # pixels: the track's thickness and the force arrow's half-thickness

    def to_pixel(self, x, y):
        """(column, row) pixel coordinates of world point(s) (x, y); arrays broadcast."""
        return self.col0 + self.scale * x, self.row0 - self.scale * y

    def pixel_index(self, x, y):
        """(row, column) integer index of the pixel that contains world point(s) (x, y)."""
        col, row = self.to_pixel(np.asarray(x, np.float64), np.asarray(y, np.float64))
        return np.floor(row).astype(int), np.floor(col).astype(int)


def _max_leaf(value) -> float:
    """The largest value of a params leaf (a scalar, or [N] per-env values)."""
    return float(np.max(np.asarray(value, np.float64)))


def _drawing(params):
    """(drawing_sizes, drawing_pose) of the system whose parameters `params` are."""
    system = system_of(params)
    if system.drawing_sizes is None or system.drawing_pose is None:
        raise ValueError(
            f"render: the system {system.name!r} has no drawing (System.drawing_sizes and "
            "drawing_pose are None)"
        )
    return system.drawing_sizes, system.drawing_pose


def _reach(params) -> tuple[float, float]:
    """(track, pole): the largest |x| a cart reaches (its limit, or 1 m with none) and the
    poles' whole length, over per-env values."""
    sizes = _drawing(params)[0](params)
    limit = _max_leaf(sizes["x_limit"][0])
    pole = _max_leaf(sizes["pole_length"][0]) + _max_leaf(sizes["pole2_length"][0])
    return (limit if math.isfinite(limit) else 1.0), pole


def camera(params, width: int = 600, height: int = 400) -> Camera:
    """The camera that fits the track (|x| <= x_limit, plus a margin) and the poles (the
    cart-pole's 2 * pole_half_length, the double pendulum's two) at any angle from a cart
    anywhere on it, centred: world x = 0 is the middle column. Per-env params ([N] leaves)
    use their largest x_limit and poles.
    """
    _check_size(width, height)
    track, pole = _reach(params)
    size = track + pole  # the world's extent from the centre, in metres
    cart_width, cart_height = 0.12 * size, 0.072 * size  # Gymnasium's 5:3 cart
    margin = 0.05 * size
    half_width = track + max(pole, cart_width / 2) + margin
    top = cart_height + pole + margin  # the pole upright
    bottom = min(cart_height - pole, 0.0) - margin  # the pole hanging down
    scale = min(width / (2 * half_width), height / (top - bottom))
    return Camera(
        width=int(width),
        height=int(height),
        scale=scale,
        col0=width / 2,
        row0=height / 2 + scale * (top + bottom) / 2,
        cart_width=cart_width,
        cart_height=cart_height,
        arrow_max=1.5 * cart_width,
        pole_radius=max(1.5, 0.012 * min(width, height)),
        stroke=max(1.0, 0.005 * min(width, height)),
    )


def _check_size(width, height) -> None:
    for name, value in (("width", width), ("height", height)):
        if not isinstance(value, int | np.integer) or isinstance(value, bool) or value < _MIN_SIZE:
            raise ValueError(f"render: {name}={value!r} is invalid; expected an int >= {_MIN_SIZE}")


# --- drawing on the pixel grid (jax) ------------------------------------------------------


@struct.dataclass
class _Frame:
    """What changes from frame to frame; every field is [N] float32 (or scalar inside vmap)."""

    x: jax.Array
    theta: jax.Array
    force: jax.Array  # newtons; 0 draws no arrow
    pole_length: jax.Array  # metres, pivot to tip
    theta2: jax.Array  # the second pole's absolute angle (a double pendulum)
    pole2_length: jax.Array  # metres; 0: no second pole
    force_max: jax.Array
    x_limit: jax.Array


def _capsule(col, row, p, q, radius):
    """[H, W] mask of pixels within `radius` of the segment p -> q (pixel coordinates)."""
    e_col, e_row = q[0] - p[0], q[1] - p[1]
    d_col, d_row = col - p[0], row - p[1]
    length_sq = jnp.maximum(e_col * e_col + e_row * e_row, 1e-12)
    t = jnp.clip((d_col * e_col + d_row * e_row) / length_sq, 0.0, 1.0)
    o_col, o_row = d_col - t * e_col, d_row - t * e_row
    return o_col * o_col + o_row * o_row <= radius * radius


def _arrow(cam: Camera, col, row, frame: _Frame):
    """[H, W] mask of the force arrow: horizontal at the cart's mid-height, from the cart's
    side in the force's direction, cam.arrow_max * force / force_max long (head included)."""
    direction = jnp.sign(frame.force)
    start = cam.col0 + cam.scale * (frame.x + direction * cam.cart_width / 2)
    length = cam.scale * cam.arrow_max * jnp.abs(frame.force) / frame.force_max
    head = jnp.minimum(4.0 * cam.stroke + 2.0, length)  # short arrows keep a head in scale
    along = (col - start) * direction
    across = jnp.abs(row - (cam.row0 - cam.scale * cam.cart_height / 2))
    shaft = (along >= 0) & (along <= length - head) & (across <= cam.stroke)
    tip = (along > length - head) & (along <= length) & (across <= 0.6 * (length - along))
    return (length > 0) & (shaft | tip)


def _draw_frame(cam: Camera, frame: _Frame) -> jax.Array:
    """[H, W, 3] uint8 picture of one frame (no label)."""
    col = jnp.arange(cam.width, dtype=jnp.float32)[None, :] + 0.5  # pixel centres
    row = jnp.arange(cam.height, dtype=jnp.float32)[:, None] + 0.5
    cart_col = cam.col0 + cam.scale * frame.x
    cart_top = cam.row0 - cam.scale * cam.cart_height
    limit_cols = jnp.abs(jnp.abs(col - cam.col0) - cam.scale * frame.x_limit)
    pivot = (cart_col, cart_top)
    pole = cam.scale * frame.pole_length
    tip = (cart_col + pole * jnp.sin(frame.theta), cart_top - pole * jnp.cos(frame.theta))
    pole2 = cam.scale * frame.pole2_length
    tip2 = (tip[0] + pole2 * jnp.sin(frame.theta2), tip[1] - pole2 * jnp.cos(frame.theta2))
    has_second = frame.pole2_length > 0
    layers = [  # later layers are drawn over earlier ones
        ((row >= cam.row0) & (row <= cam.row0 + cam.stroke), TRACK),
        ((limit_cols <= cam.stroke) & (row >= cart_top) & (row <= cam.row0), LIMIT),
        (
            (jnp.abs(col - cart_col) <= cam.scale * cam.cart_width / 2)
            & (row >= cart_top)
            & (row <= cam.row0),
            CART,
        ),
        (_arrow(cam, col, row, frame), FORCE),
        (_capsule(col, row, pivot, tip, cam.pole_radius), POLE),
        (has_second & _capsule(col, row, tip, tip2, cam.pole_radius), POLE),
        ((col - pivot[0]) ** 2 + (row - pivot[1]) ** 2 <= cam.pole_radius**2, AXLE),
        (has_second & ((col - tip[0]) ** 2 + (row - tip[1]) ** 2 <= cam.pole_radius**2), AXLE),
    ]
    image = jnp.broadcast_to(jnp.asarray(BACKGROUND, jnp.uint8), (cam.height, cam.width, 3))
    for mask, colour in layers:
        image = jnp.where(mask[..., None], jnp.asarray(colour, jnp.uint8), image)
    return image


@jax.jit
def _draw_frames(cam: Camera, frames: _Frame) -> jax.Array:
    """[N, H, W, 3] uint8 pictures of N frames. Compiled once per (height, width, N): the
    camera's and the frames' floats are traced, so new params or states do not recompile."""
    return jax.vmap(_draw_frame, in_axes=(None, 0))(cam, frames)


def _draw_all(cam: Camera, frames: _Frame) -> np.ndarray:
    """[N, H, W, 3] uint8: the frames drawn in chunks of a fixed size, the last one padded."""
    n = frames.x.shape[0]
    chunk = 1 if n == 1 else _CHUNK
    padded = jax.tree.map(lambda a: np.pad(a, (0, -n % chunk), mode="edge"), frames)
    out = np.empty((n, cam.height, cam.width, 3), np.uint8)
    for start in range(0, n, chunk):
        part = jax.tree.map(operator.itemgetter(slice(start, start + chunk)), padded)
        out[start : start + chunk] = np.asarray(_draw_frames(cam, part))[: n - start]
    return out


# --- the label (PIL, on the host) --------------------------------------------------------


def frame_label(step: int, dt: float, force: float | None = None) -> str:
    """The text drawn on a frame, e.g. 'step 12  t = 0.12 s  F = +5.0 N'."""
    label = f"step {step}  t = {step * dt:.2f} s"
    return label if force is None else f"{label}  F = {force:+.1f} N"


@functools.lru_cache(maxsize=8)
def _font(size: int):
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1 has only the fixed-size bitmap font
        return ImageFont.load_default()


def _draw_labels(images: np.ndarray, labels: list[str]) -> None:
    """Write labels[i] at the top-left of images[i] [N, H, W, 3], in place."""
    font_size = max(9, images.shape[1] // 20)  # readable where TensorBoard shrinks a frame
    strip = min(images.shape[1], 2 * font_size)  # only the top rows go through PIL
    font = _font(font_size)
    for image, label in zip(images, labels, strict=True):
        top = Image.fromarray(image[:strip])
        ImageDraw.Draw(top).text((font_size // 2, font_size // 3), label, fill=TEXT, font=font)
        image[:strip] = np.asarray(top)


# --- the public entry points ---------------------------------------------------------------


def _broadcast(value, batch_shape, name: str) -> np.ndarray:
    """`value` broadcast to `batch_shape`; ValueError naming both shapes otherwise."""
    value = np.asarray(value)
    try:
        return np.broadcast_to(value, batch_shape)
    except ValueError as err:
        raise ValueError(
            f"render: {name} has shape {value.shape}, which does not broadcast to the "
            f"state's batch shape {batch_shape}"
        ) from err


def _frames(force, batch_shape, fields: dict) -> _Frame:
    """The flat [N] float32 per-frame inputs of a state of `batch_shape`; `fields`: the
    sizes and the pose."""

    def flat(value, name):
        return _broadcast(value, batch_shape, name).astype(np.float32).ravel()

    drawn = {field: flat(value, name) for field, (value, name) in fields.items()}
    return _Frame(force=flat(0.0 if force is None else force, "force"), **drawn)


def _labels(params: Params, state, force, time, batch_shape) -> list[str] | None:
    """One label per frame (flat), or None when there is no time to show."""
    if time is None:
        time = getattr(state, "time", None)
    if time is None:
        return None
    steps = _broadcast(time, batch_shape, "time").ravel()
    if not np.issubdtype(steps.dtype, np.integer):
        raise ValueError(f"render: time must hold integer step counts, got dtype {steps.dtype}")
    dts = _broadcast(params.dt, batch_shape, "params.dt").ravel()
    forces = (
        [None] * steps.size if force is None else _broadcast(force, batch_shape, "force").ravel()
    )
    return [
        frame_label(int(s), float(d), None if f is None else float(f))
        for s, d, f in zip(steps, dts, forces, strict=True)
    ]


def render(
    params: Params,
    state,
    *,
    force=None,
    time=None,
    width: int = 600,
    height: int = 400,
) -> np.ndarray:
    """RGB pictures of `state`: uint8 [*batch, height, width, 3].

    Args:
      params: the env's parameters; leaves may be scalars or per-env values that broadcast
        against the batch (e.g. [B] from `rlcart.randomize` with states [T, B]).
      state: a `CartPoleEnvState` or `CartPoleState` (anything with x and theta) whose fields share
        a leading batch shape: scalars give [H, W, 3], [T] gives [T, H, W, 3], [T, B] gives
        [T, B, H, W, 3]. For a double pendulum (`DoublePendulumParams`), its env state or
        physical state, `q` [*batch, 3].
      force: newtons applied, broadcasting to the batch shape, drawn as an arrow from the
        cart of length proportional to force / params.force_max (a double pendulum's:
        its gear); None draws none.
      time: integer step counts, broadcasting to the batch shape, shown with the time in
        seconds (step * params.dt) and the force; None uses `state.time` if the state has
        one, else draws no label.
      width, height: the picture's size in pixels; `camera(params, width, height)` gives
        its world -> pixel mapping.
    """
    cam = camera(params, width, height)
    sizes, pose = _drawing(params)
    batch_shape, fields = pose(state)
    images = _draw_all(cam, _frames(force, batch_shape, fields | sizes(params)))
    labels = _labels(params, state, force, time, batch_shape)
    if labels is not None:
        _draw_labels(images, labels)
    return images.reshape(batch_shape + (height, width, 3))


def video_fps(params: Params) -> float:
    """Frames per second that play a rollout in the env's real time: 1 / params.dt (dt is
    the time of one env step, all substeps together)."""
    dts = np.unique(np.asarray(params.dt, np.float64))
    if dts.size != 1:
        raise ValueError(
            f"video_fps: params.dt takes {dts.size} values across envs; a video has one rate"
        )
    return 1.0 / float(dts[0])


def _check_frames(frames) -> np.ndarray:
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8 or not len(frames):
        raise ValueError(
            f"save_video: frames must be a non-empty uint8 array [T, H, W, 3], got "
            f"{frames.dtype} {frames.shape}"
        )
    return frames


def _check_fps(fps) -> float:
    try:
        value = float(fps)
    except (TypeError, ValueError):
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"save_video: fps={fps!r} is invalid; expected a number > 0")
    return value


def _shared_palette(frames: np.ndarray) -> list[Image.Image] | None:
    """The frames [T, H, W, 3] as palette images with one exact palette of the colours they
    use, or None if they use more than a GIF's 256. Pillow would instead quantize every RGB
    frame on its own, which costs ~40 ms a frame at 600 x 400."""
    seen = np.zeros(1 << 24, bool)  # one flag per 24-bit colour: 16 MB
    keys = [_colour_keys(frame) for frame in frames]
    for key in keys:
        seen[key] = True
    colours = np.flatnonzero(seen)
    if colours.size > 256:
        return None
    index = np.zeros(1 << 24, np.uint8)
    index[colours] = np.arange(colours.size)
    palette = np.stack([colours >> 16, (colours >> 8) & 255, colours & 255], axis=-1)
    images = [Image.fromarray(index[key]) for key in keys]
    for image in images:
        image.putpalette(palette.astype(np.uint8).tobytes())  # turns the "L" image into "P"
    return images


def _colour_keys(frame: np.ndarray) -> np.ndarray:
    """[H, W] int32 0xRRGGBB of a frame [H, W, 3] uint8."""
    rgb = frame.astype(np.int32)
    return (rgb[..., 0] << 16) | (rgb[..., 1] << 8) | rgb[..., 2]


def _save_gif(frames: np.ndarray, path: pathlib.Path, fps: float) -> None:
    # A GIF stores each frame's delay in hundredths of a second. Each frame ends at the
    # hundredth nearest to its real end time, so the whole clip is within 10 ms of T / fps.
    ends = np.round(np.arange(len(frames) + 1) * 100.0 / fps).astype(int)
    delays_ms = [10 * int(max(d, 1)) for d in np.diff(ends)]
    if min(delays_ms) < 20:
        warnings.warn(
            f"save_video: {path}: {fps:g} fps needs GIF delays under 20 ms, which browsers "
            "play as 100 ms; save frames[::k] at fps / k, or use .mp4",
            stacklevel=3,
        )
    images = _shared_palette(frames) or [Image.fromarray(frame) for frame in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=delays_ms, loop=0)


def _save_mp4(frames: np.ndarray, path: pathlib.Path, fps: float) -> None:
    # Imported here, not at the top: imageio (and its ffmpeg) loads only to write an MP4.
    import imageio.v3 as iio

    # H.264 in yuv420p needs an even width and height: repeat the last row or column.
    pad_rows, pad_cols = frames.shape[1] % 2, frames.shape[2] % 2
    frames = np.pad(frames, ((0, 0), (0, pad_rows), (0, pad_cols), (0, 0)), mode="edge")
    with warnings.catch_warnings():
        # imageio-ffmpeg starts ffmpeg with fork + exec; the child runs no Python or JAX
        # code before exec, so JAX's warning about forking a multithreaded process is moot.
        warnings.filterwarnings("ignore", "os.fork", RuntimeWarning)
        iio.imwrite(
            path,
            frames,
            plugin="FFMPEG",
            fps=fps,
            codec="libx264",
            pixelformat="yuv420p",
            macro_block_size=1,
        )


def save_video(frames: np.ndarray, path, fps: float) -> pathlib.Path:
    """Write frames uint8 [T, H, W, 3] to `path` and return it as a Path.

    `.gif`: an animated GIF that loops, written with Pillow. GIF delays are whole
    hundredths of a second, so each frame is shown for 1 / fps rounded to 10 ms, with the
    rounding spread so the clip lasts T / fps to within 10 ms; browsers show delays under
    20 ms as 100 ms, so above 50 fps a warning suggests subsampling. Pillow merges
    identical consecutive frames into one with their summed delay: the playback is the
    same, but the file may hold fewer than T frames.
    `.mp4`: H.264 (yuv420p) at `fps`, written with imageio's ffmpeg plugin; an odd width or
    height is padded by one pixel, repeating the edge.
    """
    path = pathlib.Path(path)
    if path.suffix.lower() not in VIDEO_SUFFIXES:
        raise ValueError(
            f"save_video: cannot write {path}: suffix {path.suffix!r} is not one of "
            f"{', '.join(VIDEO_SUFFIXES)}"
        )
    frames = _check_frames(frames)
    fps = _check_fps(fps)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".gif":
        _save_gif(frames, path, fps)
    else:
        _save_mp4(frames, path, fps)
    return path
