"""The episode in MuJoCo's own renderer: offscreen frames to a video or image, or the viewer.

Offscreen rendering needs an OpenGL backend chosen before mujoco is first imported (mujoco
reads ``MUJOCO_GL`` at import): an explicit ``MUJOCO_GL`` is respected; otherwise ``egl`` where
an NVIDIA GPU is present and ``osmesa`` (software, Mesa's libOSMesa) elsewhere. A backend whose
library is missing is reported as one line naming what to install, never as a traceback.

The flown motion is replayed, not re-simulated: the episode runs once (``run_episode`` with a
``Trace``), and every frame places the drone at the exact double-integrator position at its
time (``navsim.figures.episode.flown_path``). Objects keep the colours of ``build_model`` (id
blue, ood red, bg translucent grey); the goal, the start and the path flown so far are drawn as
scene decorations. The chase camera looks at the drone from behind its direction of travel.

Frames are encoded with imageio's ffmpeg plugin (.mp4, libx264) or Pillow (.gif, and .png:
one frame a still image, several an animated PNG).
"""

from __future__ import annotations

import ctypes.util
import math
import os
import platform
import sys
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from navsim.agents import Agent
from navsim.config import DroneConfig, Scenario
from navsim.world import World

if TYPE_CHECKING:
    import mujoco

VIDEO_SUFFIXES = (".mp4", ".gif", ".png")
DEFAULT_VIDEO_FRAMES = 150
"""Frames of a video when none are asked for: 6 s at 25 frames per second."""
DEFAULT_FPS = 25.0

CHASE_DISTANCE_M = 9.0
CHASE_ELEVATION_DEG = -20.0
FLOOR_GRID_M = 10.0
FLOOR_LINE_RGBA = (0.45, 0.47, 0.5, 1.0)
SKY_TOP_RGB = (150, 185, 225)
SKY_HORIZON_RGB = (215, 228, 240)
"""The model has no skybox, so MuJoCo clears to black; black pixels are painted as sky."""
HEADING_WINDOW_S = 1.5
"""The camera points along the displacement over this much past flight."""
HEADING_SMOOTHING = 0.25
"""Fraction of the heading change the camera follows per frame (no jerky swings)."""

_LIBRARIES = {"osmesa": "OSMesa", "egl": "EGL"}
_PACKAGES = {"osmesa": "libosmesa6", "egl": "libegl1"}


class RenderUnavailable(RuntimeError):
    """Offscreen rendering cannot run here; the message is one line saying what to do."""


def has_nvidia_gpu() -> bool:
    """True where an NVIDIA driver is loaded (EGL then renders on the GPU)."""
    return Path("/proc/driver/nvidia/version").exists() or any(Path("/dev").glob("nvidia[0-9]*"))


def choose_backend(environ: Mapping[str, str] | None = None, *, gpu: bool | None = None) -> str:
    """The offscreen OpenGL backend: ``MUJOCO_GL`` if set, else egl with a GPU, else osmesa."""
    environ = os.environ if environ is None else environ
    explicit = environ.get("MUJOCO_GL", "").strip().lower()
    if explicit:
        return explicit
    if platform.system() != "Linux":
        return "glfw"
    return "egl" if (has_nvidia_gpu() if gpu is None else gpu) else "osmesa"


def missing_library(backend: str, *, find: Callable[[str], str | None] | None = None) -> str | None:
    """A one-line message when ``backend``'s system library cannot be found, else None.

    Args:
        backend: a ``MUJOCO_GL`` value.
        find: library lookup by short name (default: ``ctypes.util.find_library``).
    """
    find = find or ctypes.util.find_library
    library = _LIBRARIES.get(backend)
    if library is None or find(library) is not None:
        return None
    package = _PACKAGES[backend]
    if backend == "osmesa":
        return (
            "offscreen rendering needs OSMesa (MUJOCO_GL=osmesa): install the package "
            f"{package} (apt-get install {package}), or set MUJOCO_GL=egl on a machine with a GPU"
        )
    return f"offscreen rendering with MUJOCO_GL=egl needs libEGL: install {package}"


def configure_gl() -> str:
    """Choose the backend and export ``MUJOCO_GL`` (and ``PYOPENGL_PLATFORM``) for mujoco.

    Must run before mujoco is first imported in this process; where it already was with
    another backend, rendering is refused with a message rather than failing inside OpenGL.

    Returns:
        The backend name.

    Raises:
        RenderUnavailable: a missing library, or mujoco imported earlier with another backend.
    """
    backend = choose_backend()
    problem = missing_library(backend)
    if problem:
        raise RenderUnavailable(problem)
    if "mujoco" in sys.modules:
        from mujoco.rendering.classic import gl_context

        loaded = getattr(gl_context, "_MUJOCO_GL", "")
        if loaded != backend:
            raise RenderUnavailable(
                f"mujoco was imported with MUJOCO_GL={loaded!r} before rendering chose "
                f"{backend!r}: set MUJOCO_GL={backend} in the environment"
            )
        return backend
    os.environ["MUJOCO_GL"] = backend
    platform_name = os.environ.get("PYOPENGL_PLATFORM", "")
    if backend in _LIBRARIES:
        if platform_name and platform_name.lower() != backend:
            raise RenderUnavailable(
                f"PYOPENGL_PLATFORM={platform_name} conflicts with MUJOCO_GL={backend}: "
                "unset PYOPENGL_PLATFORM"
            )
        os.environ["PYOPENGL_PLATFORM"] = backend
    return backend


@dataclass(frozen=True)
class Replay:
    """An episode to show: its world, the exact flown motion and its record."""

    world: World
    times_s: np.ndarray
    path_m: np.ndarray
    goal_m: np.ndarray
    goal_radius_m: float
    result: dict

    def position(self, t: float) -> np.ndarray:
        """The drone's position (m) at time ``t`` (s), held at the ends."""
        return np.array([np.interp(t, self.times_s, self.path_m[:, k]) for k in range(3)])

    @property
    def duration_s(self) -> float:
        """Time from the start to the episode's end."""
        return float(self.times_s[-1])


def replay_episode(scenario: Scenario, agent: Agent, *, n_objects: int, seed: int) -> Replay:
    """Fly the episode once with a trace and keep what the pictures need."""
    from navsim.episode import Trace, run_episode
    from navsim.figures.episode import flown_path
    from navsim.world import scenario_world

    world = scenario_world(scenario, n_objects, seed)
    trace = Trace()
    run_episode(scenario, agent, n_objects=n_objects, seed=seed, trace=trace, world=world)
    times, path = flown_path(
        trace.steps, end_time_s=trace.result["time_s"], dt_s=scenario.drone.dt_s
    )
    return Replay(
        world=world,
        times_s=times,
        path_m=path,
        goal_m=np.asarray(scenario.world.goal_m, dtype=float),
        goal_radius_m=scenario.world.goal_radius_m,
        result=trace.result,
    )


def frame_times(duration_s: float, frames: int) -> np.ndarray:
    """``frames`` times evenly over [0, duration]; a single frame shows the end."""
    if frames < 1:
        raise ValueError(f"frames must be >= 1, got {frames}")
    if frames == 1:
        return np.array([duration_s])
    return np.linspace(0.0, duration_s, frames)


def chase_headings(replay: Replay, times: np.ndarray) -> np.ndarray:
    """Camera azimuth (degrees) per frame: behind the direction flown, smoothed."""
    goal_direction = replay.goal_m[:2] - replay.path_m[0, :2]
    heading = math.degrees(math.atan2(goal_direction[1], goal_direction[0]))
    out = np.empty(len(times))
    for k, t in enumerate(times):
        step = replay.position(t) - replay.position(t - HEADING_WINDOW_S)
        if np.hypot(step[0], step[1]) > 0.3:
            target = math.degrees(math.atan2(step[1], step[0]))
            delta = (target - heading + 180.0) % 360.0 - 180.0
            heading += delta * (1.0 if k == 0 else HEADING_SMOOTHING)
        out[k] = heading
    return out


def _add_geom(scene, geom_type, size, position, rgba) -> None:
    import mujoco

    if scene.ngeom >= scene.maxgeom:
        return
    mujoco.mjv_initGeom(
        scene.geoms[scene.ngeom],
        geom_type,
        np.asarray(size, dtype=float),
        np.asarray(position, dtype=float),
        np.eye(3).ravel(),
        np.asarray(rgba, dtype=np.float32),
    )
    scene.ngeom += 1


def _add_segment(scene, start, end, width_m, rgba) -> None:
    import mujoco

    if scene.ngeom >= scene.maxgeom or np.allclose(start, end):
        return
    geom = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(
        geom,
        mujoco.mjtGeom.mjGEOM_CAPSULE,
        np.zeros(3),
        np.zeros(3),
        np.eye(3).ravel(),
        np.asarray(rgba, dtype=np.float32),
    )
    mujoco.mjv_connector(
        geom,
        mujoco.mjtGeom.mjGEOM_CAPSULE,
        width_m,
        np.asarray(start, dtype=float),
        np.asarray(end, dtype=float),
    )
    scene.ngeom += 1


def decorate(scene: mujoco.MjvScene, replay: Replay, t: float, *, max_segments: int = 200) -> None:
    """Add the floor (a 10 m grid), the start, the goal and the path flown up to ``t``."""
    import mujoco

    size = np.asarray(replay.world.config.size_m, dtype=float)
    _add_geom(
        scene,
        mujoco.mjtGeom.mjGEOM_BOX,
        [size[0] / 2, size[1] / 2, 0.02],
        [size[0] / 2, size[1] / 2, -0.02],
        [0.82, 0.84, 0.86, 1.0],
    )
    box = mujoco.mjtGeom.mjGEOM_BOX
    for x in np.arange(0.0, size[0] + 1e-9, FLOOR_GRID_M):
        _add_geom(scene, box, [0.06, size[1] / 2, 0.01], [x, size[1] / 2, 0.0], FLOOR_LINE_RGBA)
    for y in np.arange(0.0, size[1] + 1e-9, FLOOR_GRID_M):
        _add_geom(scene, box, [size[0] / 2, 0.06, 0.01], [size[0] / 2, y, 0.0], FLOOR_LINE_RGBA)
    _add_geom(
        scene,
        mujoco.mjtGeom.mjGEOM_SPHERE,
        [replay.goal_radius_m, 0, 0],
        replay.goal_m,
        [0.2, 0.8, 0.2, 0.15],
    )
    _add_geom(
        scene, mujoco.mjtGeom.mjGEOM_SPHERE, [0.35, 0, 0], replay.path_m[0], [0.2, 0.7, 0.2, 1.0]
    )
    flown = replay.path_m[replay.times_s <= t]
    if len(flown) > max_segments + 1:
        flown = flown[np.linspace(0, len(flown) - 1, max_segments + 1).astype(int)]
    points = np.vstack([flown, replay.position(t)]) if len(flown) else flown
    for a, b in zip(points[:-1], points[1:]):
        _add_segment(scene, a, b, 0.05, [0.95, 0.75, 0.1, 0.9])


def render_frames(
    replay: Replay,
    drone: DroneConfig,
    times: np.ndarray,
    *,
    width: int = 640,
    height: int = 480,
) -> Iterator[tuple[float, np.ndarray]]:
    """(time s, (height, width, 3) uint8 frame) at each of ``times``, from the chase camera.

    Call ``configure_gl`` first (before mujoco is imported).

    Raises:
        RenderUnavailable: when the OpenGL context cannot be made.
    """
    import mujoco

    from navsim.physics import build_model

    model = build_model(replay.world, drone)
    model.vis.global_.offwidth = max(int(width), model.vis.global_.offwidth)
    model.vis.global_.offheight = max(int(height), model.vis.global_.offheight)
    model.vis.headlight.ambient[:] = 0.35
    model.vis.headlight.diffuse[:] = 0.6
    model.vis.map.zfar = 200.0
    data = mujoco.MjData(model)
    try:
        renderer = mujoco.Renderer(model, height=int(height), width=int(width))
    except Exception as exc:  # noqa: BLE001 - any OpenGL failure becomes one line
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        backend = os.environ.get("MUJOCO_GL", "")
        raise RenderUnavailable(
            f"cannot create an OpenGL context (MUJOCO_GL={backend}): {first}"
        ) from None
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.distance = CHASE_DISTANCE_M
    camera.elevation = CHASE_ELEVATION_DEG
    try:
        for t, azimuth in zip(times, chase_headings(replay, times)):
            data.qpos[:] = replay.position(t)
            mujoco.mj_forward(model, data)
            camera.lookat[:] = data.qpos
            camera.azimuth = azimuth
            renderer.update_scene(data, camera)
            decorate(renderer.scene, replay, t)
            yield float(t), with_sky(renderer.render())
    finally:
        renderer.close()


def with_sky(image: np.ndarray) -> np.ndarray:
    """The frame with its background (pure black: nothing drawn) as a vertical sky gradient."""
    image = np.array(image, dtype=np.uint8, copy=True)
    empty = ~image.any(axis=2)
    if empty.any():
        rows = np.linspace(0.0, 1.0, image.shape[0])[:, None]
        sky = (1 - rows) * np.array(SKY_TOP_RGB) + rows * np.array(SKY_HORIZON_RGB)
        sky = np.broadcast_to(sky[:, None, :], image.shape).astype(np.uint8)
        image[empty] = sky[empty]
    return image


def _caption(image: np.ndarray, lines: list[str]) -> np.ndarray:
    from PIL import Image, ImageDraw

    picture = Image.fromarray(image)
    draw = ImageDraw.Draw(picture)
    y = 4
    for line in lines:
        draw.text((6, y), line, fill=(255, 255, 255), stroke_width=2, stroke_fill=(0, 0, 0))
        y += 14
    return np.asarray(picture)


def write_frames(frames: Iterable[np.ndarray], out: str | Path, *, fps: float = DEFAULT_FPS) -> int:
    """Encode frames: .mp4 with imageio-ffmpeg (libx264), .gif / .png (APNG) with Pillow.

    A video is written as the frames come (any length fits in memory); a GIF or PNG holds them
    all. A single frame to .png is a plain still image.

    Returns:
        The number of frames written.

    Raises:
        RenderUnavailable: .mp4 without imageio or imageio-ffmpeg installed.
        ValueError: for another suffix or no frames.
    """
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise ValueError(f"{out}: the output must end in {', '.join(VIDEO_SUFFIXES)}")
    out.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".mp4":
        try:
            import imageio.v2 as imageio
            import imageio_ffmpeg  # noqa: F401 - the ffmpeg binary imageio writes with
        except ImportError:
            raise RenderUnavailable(
                "writing .mp4 needs imageio and imageio-ffmpeg: pip install imageio imageio-ffmpeg"
            ) from None
        count = 0
        writer = imageio.get_writer(
            out,
            format="FFMPEG",
            mode="I",
            fps=fps,
            codec="libx264",
            quality=7,
            macro_block_size=2,
            ffmpeg_log_level="error",
        )
        with writer:
            for frame in frames:
                writer.append_data(frame)
                count += 1
        if count == 0:
            out.unlink(missing_ok=True)
            raise ValueError("no frames to write")
        return count
    from PIL import Image

    images = [Image.fromarray(frame) for frame in frames]
    if not images:
        raise ValueError("no frames to write")
    if len(images) == 1:
        images[0].save(out)
        return 1
    duration = max(20, int(round(1000.0 / fps)))
    if suffix == ".gif":
        reference = images[len(images) // 2].quantize(colors=255, method=Image.Quantize.FASTOCTREE)
        images = [im.quantize(palette=reference, dither=Image.Dither.NONE) for im in images]
    images[0].save(out, save_all=True, append_images=images[1:], duration=duration, loop=0)
    return len(images)


@dataclass(frozen=True)
class RenderResult:
    """What ``render_episode`` wrote."""

    path: Path
    frames: int
    width: int
    height: int
    backend: str
    record: dict


def render_episode(
    scenario: Scenario,
    agent: Agent,
    *,
    n_objects: int,
    seed: int,
    out: str | Path,
    frames: int | None = None,
    width: int = 640,
    height: int = 480,
    fps: float = DEFAULT_FPS,
    on_frame: Callable[[int, int], None] | None = None,
) -> RenderResult:
    """Fly one episode and render it with the chase camera to ``out`` (.mp4, .gif or .png).

    Args:
        scenario: the simulation parameters.
        agent: the agent flying.
        n_objects: N.
        seed: the episode seed.
        out: the file; its suffix picks the encoder.
        frames: frames evenly spread over the episode (default: 1 for .png, else 150); a
            single frame shows the end of the episode.
        width: frame width in pixels.
        height: frame height in pixels.
        fps: frames per second of a video.
        on_frame: called as ``on_frame(done, total)`` after each frame is drawn (progress).

    Raises:
        RenderUnavailable: no usable OpenGL backend or encoder (one line saying what to install).
        ValueError: a bad suffix, size or frame count.
    """
    out = Path(out)
    if out.suffix.lower() not in VIDEO_SUFFIXES:
        raise ValueError(f"{out}: the output must end in {', '.join(VIDEO_SUFFIXES)}")
    if width < 16 or height < 16:
        raise ValueError(f"frames must be at least 16 x 16 pixels, got {width} x {height}")
    if frames is None:
        frames = 1 if out.suffix.lower() == ".png" else DEFAULT_VIDEO_FRAMES
    backend = configure_gl()
    replay = replay_episode(scenario, agent, n_objects=n_objects, seed=seed)
    times = frame_times(replay.duration_s, frames)
    record = replay.result
    title = f"{record['agent']}  N={n_objects}  seed={seed}"
    end = f"   {record['outcome']}" + ("  UNSAFE" if record["unsafe"] else "")

    def captioned() -> Iterator[np.ndarray]:
        frames = render_frames(replay, scenario.drone, times, width=width, height=height)
        for done, (t, image) in enumerate(frames, start=1):
            last = t >= times[-1] - 1e-9
            yield _caption(image, [title, f"t = {t:5.1f} s" + (end if last else "")])
            if on_frame is not None:
                on_frame(done, len(times))

    count = write_frames(captioned(), out, fps=fps)
    return RenderResult(out, count, int(width), int(height), backend, record)


def has_display(environ: Mapping[str, str] | None = None) -> bool:
    """True where a window can open: macOS and Windows, or Linux with X11 / Wayland."""
    environ = os.environ if environ is None else environ
    if platform.system() in ("Darwin", "Windows"):
        return True
    return bool(environ.get("DISPLAY") or environ.get("WAYLAND_DISPLAY"))


def view_episode(
    scenario: Scenario, agent: Agent, *, n_objects: int, seed: int, speed: float = 2.0
) -> dict:
    """Replay the episode in MuJoCo's interactive viewer, in a loop, until it is closed.

    Args:
        scenario: the simulation parameters.
        agent: the agent flying.
        n_objects: N.
        seed: the episode seed.
        speed: simulated seconds per wall-clock second.

    Returns:
        The episode record.

    Raises:
        RenderUnavailable: where no display exists (no window can open).
    """
    import time

    if not has_display():
        raise RenderUnavailable(
            "no display here (DISPLAY and WAYLAND_DISPLAY are unset): the viewer needs a "
            "desktop; use navsim render --out FILE.mp4 instead"
        )
    import mujoco
    import mujoco.viewer

    from navsim.physics import build_model

    replay = replay_episode(scenario, agent, n_objects=n_objects, seed=seed)
    model = build_model(replay.world, scenario.drone)
    data = mujoco.MjData(model)
    pause_s = 2.0
    try:
        viewer = mujoco.viewer.launch_passive(model, data)
    except Exception as exc:  # noqa: BLE001 - e.g. macOS outside mjpython, no GL
        raise RenderUnavailable(f"cannot open the MuJoCo viewer: {exc}") from None
    with viewer:
        start = time.perf_counter()
        while viewer.is_running():
            t = ((time.perf_counter() - start) * speed) % (replay.duration_s + pause_s)
            t = min(t, replay.duration_s)
            data.qpos[:] = replay.position(t)
            mujoco.mj_forward(model, data)
            with viewer.lock():
                viewer.user_scn.ngeom = 0
                decorate(viewer.user_scn, replay, t)
            viewer.sync()
            time.sleep(1.0 / 60.0)
    return replay.result
