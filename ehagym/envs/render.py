"""Rendering of the hydraulic environments (pygame, optional extra ``render``) and episode videos.

``render_mode="rgb_array"`` returns an ``(H, W, 3)`` uint8 frame; ``"human"`` shows the same frame
in a window at the env's ``render_fps`` when a display exists (``DISPLAY`` or ``WAYLAND_DISPLAY``
on Linux); without one it draws into SDL's dummy video driver (no window, no error), so headless
machines can still run and check a ``"human"`` env. A frame shows:

* ``EHA-v0``: the cylinder (barrel, piston at its position, rod, the moving mass and the load
  spring), each chamber filled with a colour for its pressure (blue 0 bar to red 40 bar gauge), and
  the reference position as a green marker;
* ``HydraulicArm-v0``: the arm (links, payload) and, as a thin green ghost, the arm at the
  reference; both cylinders between their mount pivots, drawn with their barrels, pistons and the
  two chambers coloured by pressure;
* the time and the tracking errors [mm] as text.

:func:`save_video` writes frames as a GIF (pillow) or MP4 (needs ``imageio-ffmpeg``);
:func:`record_episode` runs a policy and records every ``every``-th step.
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium.error import DependencyNotInstalled
from numpy.typing import NDArray

__all__ = ["Renderer", "pressure_colour", "record_episode", "save_video"]

WIDTH, HEIGHT = 600, 400
_P_TOP = 40e5  # pressure drawn fully red [Pa]


def pressure_colour(p: float, p_top: float = _P_TOP) -> tuple[int, int, int]:
    """RGB colour of a gauge pressure [Pa]: blue at 0, through purple, red at ``p_top`` and above."""
    s = min(max(p / p_top, 0.0), 1.0)
    return int(40 + 215 * s), int(60 * (1 - abs(2 * s - 1))), int(40 + 215 * (1 - s))


def _has_display() -> bool:
    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


class Renderer:
    """Draws one env's state (see the module docstring).

    Parameters
    ----------
    model : PlantModel
        The env's plant model (``EHAModel`` or ``ArmModel``).
    render_mode : {"rgb_array", "human"}
        Where the frame goes.
    fps : int
        Frame rate of the human window [1/s].
    """

    def __init__(self, model: Any, render_mode: str, fps: int = 50) -> None:
        try:
            import pygame
        except ImportError as err:  # pragma: no cover - pygame is in the "render" extra
            raise DependencyNotInstalled('pygame is not installed: pip install "ehagym[render]"') from err
        self.headless = render_mode == "human" and not _has_display()
        if self.headless:
            # no display: SDL's dummy video driver keeps "human" mode working (and checkable) without
            # a window; frames can still be saved through rgb_array
            os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
        self._pg = pygame
        self.model = model
        self.render_mode = render_mode
        self.fps = fps
        pygame.font.init()
        self._font = pygame.font.Font(None, 20)
        self._surf = pygame.Surface((WIDTH, HEIGHT))
        self._window: Any = None
        self._clock: Any = None
        if render_mode == "human":
            pygame.display.init()
            self._window = pygame.display.set_mode((WIDTH, HEIGHT))
            pygame.display.set_caption(f"ehagym {model.name}")
            self._clock = pygame.time.Clock()

    # ---- primitives --------------------------------------------------------------------------
    def _segment(self, p0: NDArray, p1: NDArray, width: int, colour: tuple[int, int, int]) -> None:
        d = p1 - p0
        n = np.array([-d[1], d[0]]) / (np.hypot(*d) + 1e-12) * width / 2
        pts = [p0 + n, p1 + n, p1 - n, p0 - n]
        self._pg.draw.polygon(self._surf, colour, [tuple(map(float, p)) for p in pts])

    def _cylinder(
        self,
        base: NDArray,
        end: NDArray,
        y: float,
        p_a: float,
        p_b: float,
        y_d: float,
        act: Any,
        px_per_m: float,
    ) -> None:
        """Draw a cylinder from its base pivot (cap end) to its rod end, in pixels."""
        pg = self._pg
        d = end - base
        d = d / (np.hypot(*d) + 1e-12)
        half = 0.5 * act.stroke
        start = base + d * 0.01 * px_per_m
        stop = start + d * (act.stroke + 0.01) * px_per_m
        piston = start + d * (half + y + 0.005) * px_per_m
        self._segment(start, piston, 16, pressure_colour(p_a))  # cap-side chamber
        self._segment(piston, stop, 16, pressure_colour(p_b))  # rod-side chamber
        self._segment(piston, end, 5, (170, 170, 170))  # rod
        self._segment(piston - d * 2, piston + d * 2, 18, (30, 30, 30))  # piston
        ref = start + d * (half + y_d + 0.005) * px_per_m
        pg.draw.circle(self._surf, (0, 170, 0), tuple(map(float, ref)), 4)
        pg.draw.circle(self._surf, (60, 60, 60), tuple(map(float, base)), 4)
        pg.draw.circle(self._surf, (60, 60, 60), tuple(map(float, end)), 4)

    def _text(self, lines: Sequence[str]) -> None:
        for k, line in enumerate(lines):
            self._surf.blit(self._font.render(line, True, (20, 20, 20)), (10, 10 + 18 * k))

    # ---- scenes ------------------------------------------------------------------------------
    def _draw_eha(self, x: NDArray, info: dict[str, Any], ep: Any) -> None:
        act = ep.actuators[0]
        s = 3000.0  # px/m
        base = np.array([60.0, 200.0])
        y, p_a, p_b = float(x[0]), float(x[2]), float(x[3])
        end = base + np.array([(0.01 + act.stroke + 0.03 + y) * s, 0.0])
        self._cylinder(base, end, y, p_a, p_b, float(info["y_d"][0]), act, s)
        pg = self._pg
        mass = pg.Rect(int(end[0]), 175, 40, 50)
        pg.draw.rect(self._surf, (90, 90, 140), mass)
        wall = WIDTH - 30
        pg.draw.line(self._surf, (0, 0, 0), (wall, 150), (wall, 250), 4)
        zig = np.linspace(end[0] + 40, wall, 12)
        pts = [(float(px), 200.0 + (8.0 if k % 2 else -8.0) * (0 < k < 11)) for k, px in enumerate(zig)]
        pg.draw.lines(self._surf, (60, 60, 60), False, pts, 2)
        e = 1e3 * float(info["e"][0])
        self._text(
            [
                f"EHA-v0   t = {float(info['t']):6.3f} s",
                f"e = {e:+7.3f} mm",
                f"p_a = {p_a / 1e5:5.1f} bar   p_b = {p_b / 1e5:5.1f} bar",
            ]
        )

    def _draw_arm(self, x: NDArray, info: dict[str, Any], ep: Any) -> None:
        from ehagym.physics import arm as _arm

        params = ep.params
        geo = params.arm
        s = 520.0  # px/m
        origin = np.array([230.0, 170.0])

        def px(p: NDArray) -> NDArray:
            return origin + np.array([p[0], -p[1]]) * s

        def joints(q: NDArray) -> tuple[NDArray, NDArray, NDArray]:
            elbow = np.array([geo.l1 * math.cos(q[0]), geo.l1 * math.sin(q[0])])
            tip = elbow + np.array([geo.l2 * math.cos(q[0] + q[1]), geo.l2 * math.sin(q[0] + q[1])])
            return np.zeros(2), elbow, tip

        pg = self._pg
        q = np.asarray(x[:2], dtype=float)
        # reference ghost: the joint angles at the reference cylinder positions
        try:
            q_d = np.array(
                [
                    float(_arm.joint_from_cylinder(info["y_d"][i], 0.0, 0.0, m)[0])
                    for i, m in enumerate(geo.mounts)
                ]
            )
            g = [px(p) for p in joints(q_d)]
            pg.draw.lines(self._surf, (0, 170, 0), False, [tuple(map(float, p)) for p in g], 2)
            pg.draw.circle(self._surf, (0, 170, 0), tuple(map(float, g[2])), 6, 1)
        except ValueError:  # pragma: no cover - references stay inside the mounts' reach
            pass
        sh, el, tip = joints(q)
        pg.draw.line(
            self._surf,
            (0, 0, 0),
            (int(origin[0]) - 40, int(origin[1]) + 12),
            (int(origin[0]) + 40, int(origin[1]) + 12),
            3,
        )
        # cylinders: rod end on the driven link at b, base pivot at a from the joint
        # (schematic: the pivot arms a and b enclose the angle gamma = phi + pi/2 of the law of
        # cosines L^2 = a^2 + b^2 - 2ab cos(gamma), so the drawn cylinder has its true length)
        links = ((sh, q[0]), (el, q[0] + q[1]))
        for i, (mount, act) in enumerate(zip(geo.mounts, params.actuators, strict=True)):
            joint, link_angle = links[i]
            gamma = float(q[i] + mount.offset) + math.pi / 2
            end = joint + mount.b * np.array([math.cos(link_angle), math.sin(link_angle)])
            base_angle = link_angle - gamma
            base = joint + mount.a * np.array([math.cos(base_angle), math.sin(base_angle)])
            y_i, p_a, p_b = float(info["y"][i]), float(x[4 + 3 * i]), float(x[5 + 3 * i])
            self._cylinder(px(base), px(end), y_i, p_a, p_b, float(info["y_d"][i]), act, s)
        pg.draw.line(self._surf, (40, 40, 90), tuple(map(float, px(sh))), tuple(map(float, px(el))), 9)
        pg.draw.line(self._surf, (40, 40, 90), tuple(map(float, px(el))), tuple(map(float, px(tip))), 7)
        for p in (sh, el):
            pg.draw.circle(self._surf, (0, 0, 0), tuple(map(float, px(p))), 6)
        pg.draw.circle(self._surf, (150, 90, 30), tuple(map(float, px(tip))), max(4, int(geo.r_payload * s)))
        e = 1e3 * np.asarray(info["e"], dtype=float)
        self._text(
            [
                f"HydraulicArm-v0   t = {float(info['t']):6.3f} s",
                f"e_upper = {e[0]:+7.3f} mm   e_fore = {e[1]:+7.3f} mm",
            ]
        )

    def draw(self, x: NDArray[np.float64], info: dict[str, Any], episode: Any) -> NDArray[np.uint8] | None:
        """Draw the state ``x`` with the step's ``info``; return the frame (``rgb_array``) or ``None``."""
        self._surf.fill((255, 255, 255))
        if self.model.n_actuators == 1:
            self._draw_eha(x, info, episode)
        else:
            self._draw_arm(x, info, episode)
        # colour bar of the chamber pressures
        for k in range(100):
            self._pg.draw.line(self._surf, pressure_colour(k / 99 * _P_TOP), (480 + k, 380), (480 + k, 390))
        self._surf.blit(self._font.render("0       p [bar]      40", True, (20, 20, 20)), (470, 362))
        frame = np.transpose(np.array(self._pg.surfarray.pixels3d(self._surf)), axes=(1, 0, 2)).copy()
        if self.render_mode == "human":
            self._window.blit(self._surf, (0, 0))
            self._pg.event.pump()
            self._pg.display.flip()
            self._clock.tick(self.fps)
            return None
        return frame

    def close(self) -> None:
        """Close the window (if any)."""
        if self._window is not None:
            self._pg.display.quit()
            self._window = None


def save_video(frames: Sequence[NDArray[np.uint8]], path: str | Path, fps: float = 50.0) -> Path:
    """Write ``frames`` (``(H, W, 3)`` uint8) to ``path``: ``.gif`` (pillow) or ``.mp4`` (imageio-ffmpeg).

    Raises
    ------
    ValueError
        On an empty frame list or an unsupported suffix.
    DependencyNotInstalled
        If imageio (extra ``render``) or, for MP4, imageio-ffmpeg is missing.
    """
    path = Path(path)
    if len(frames) == 0:
        raise ValueError("save_video: no frames")
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ValueError(f"save_video: use a .gif or .mp4 path, got {path.name!r}")
    try:
        import imageio.v3 as iio
    except ImportError as err:  # pragma: no cover
        raise DependencyNotInstalled('imageio is not installed: pip install "ehagym[render]"') from err
    stack = np.stack([np.asarray(f, dtype=np.uint8) for f in frames])
    if suffix == ".gif":
        iio.imwrite(path, stack, extension=".gif", duration=1000.0 / fps, loop=0)
    else:
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError as err:
            raise DependencyNotInstalled("MP4 needs imageio-ffmpeg: pip install imageio-ffmpeg") from err
        iio.imwrite(path, stack, extension=".mp4", fps=fps)
    return path


def record_episode(
    env: Any,
    policy: Callable[[NDArray[np.float32]], NDArray[np.float32]],
    path: str | Path,
    n_steps: int | None = None,
    every: int = 20,
    seed: int | None = None,
) -> Path:
    """Run ``policy(obs) -> action`` in ``env`` (``render_mode="rgb_array"``), save every ``every``-th frame.

    The video plays in real time (``fps = 1 / (every * dt)``). Stops at the end of the episode or
    after ``n_steps`` steps.
    """
    if getattr(env, "render_mode", None) != "rgb_array":
        raise ValueError("record_episode needs an env made with render_mode='rgb_array'")
    obs, _ = env.reset(seed=seed)
    frames = [env.render()]
    k = 0
    while n_steps is None or k < n_steps:
        obs, _, terminated, truncated, _ = env.step(policy(obs))
        k += 1
        if k % every == 0:
            frames.append(env.render())
        if terminated or truncated:
            break
    fps = 1.0 / (every * env.unwrapped.dt)
    return save_video(frames, path, fps=fps)
