"""A walk's animated GIF, drawn with Pillow directly (`animate_walk`).

matplotlib spent about 0.1-0.3 s on a frame (its axes, ticks and text laid out afresh every
frame: 40-50 s for a 30-step walk's 168 frames, nine tenths of the walk's wall time); here a
frame is a few line, disc and rectangle calls on a Pillow image, drawn at `SUPERSAMPLE` times
the size and reduced (the reduction smooths the edges), then mapped onto one fixed palette
(`PALETTE`: every colour drawn and its blends with white), about 3 ms a frame.

What a frame shows, as the matplotlib GIF did: the robot (stance leg blue, swing leg red,
torso black, joints grey) in world coordinates with the camera following the hip, the ground
(dotted, with the footholds as black pillars below it; solid brown without footholds), the
x position every 0.5 m along the bottom, and the time and the step (numbered from 0, as in
summary.json) at the top.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

GIF_FRAME_S = 0.08
"""s: each frame of a walk's GIF is shown this long (12.5 frames a second; a GIF counts its
delays in hundredths of a second)."""
GIF_SPEED = 2.0
"""The GIF plays the walk this many times faster than real time."""
GIF_MAX_FRAMES = 400
"""At most this many frames (the first ones): 64 s of walking at 2x."""
PX_PER_M = 150
"""Scale of the GIF, pixels per metre (the robot is about 210 px tall)."""
VIEW_X = (-1.2, 1.4)
"""m: the camera's window in x, relative to the hip (more room ahead, where it walks)."""
VIEW_Z = (-0.12, 1.55)
"""m: the window in z (the ground at 0, the head at about 1.4 m)."""
TITLE_PX, AXIS_PX = 18, 16
"""Pixels above the scene (the time and the step) and below it (the x positions)."""
SUPERSAMPLE = 2
"""Frames are drawn this many times larger and reduced: smooth edges."""

WHITE = (255, 255, 255)
COLOURS = {"stance": (31, 119, 180), "swing": (214, 39, 40), "torso": (0, 0, 0),
           "joint": (51, 51, 51), "text": (60, 60, 60), "dots": (204, 204, 204),
           "foothold": (0, 0, 0), "ground": (139, 69, 19)}
"""RGB of each thing drawn (matplotlib's tab:blue, tab:red, black, 0.2 grey, saddlebrown)."""
BLENDS = 15
"""Blends of each colour with white in `PALETTE` (the reduced frame's smoothed edges)."""
CHAINS = ((("stance_foot", "stance_knee", "hip"), "stance"),
          (("hip", "swing_knee", "swing_foot"), "swing"),
          (("hip", "torso_top"), "torso"))


class FiguresStopped(Exception):
    """Raised inside figure drawing when its `stop()` turned true (an interrupt)."""


def _palette() -> Image.Image:
    """A "P" image holding `PALETTE`: white, each colour, and `BLENDS` blends of each with
    white."""
    colours = [WHITE]
    for rgb in dict.fromkeys(COLOURS.values()):
        for w in np.linspace(1.0, 0.0, BLENDS + 1, endpoint=False):
            colours.append(tuple(int(round(w * c + (1 - w) * 255)) for c in rgb))
    flat = [v for rgb in colours for v in rgb]
    image = Image.new("P", (1, 1))
    image.putpalette(flat + [255] * (768 - len(flat)))
    return image


PALETTE = _palette()
"""The GIF's one palette (at most 256 colours)."""


def _font(size: int):
    """matplotlib's DejaVu Sans (as in the PNGs) at `size` px, or Pillow's own font."""
    try:
        import matplotlib

        return ImageFont.truetype(str(Path(matplotlib.get_data_path()) / "fonts" / "ttf" /
                                      "DejaVuSans.ttf"), size)
    except (ImportError, OSError):
        return ImageFont.load_default(size)


class FrameDrawer:
    """Draws the frames of the walk (`frame(k)`: the world around the hip at tick k).
    robot: `Rabbit` (its `points`); result: the `WalkResult`; footholds: [(x_start, x_end)]
    m or None; ticks: the ticks that will be drawn (the background is drawn once, as one
    strip over the x they span, and each frame is cut from it)."""

    def __init__(self, robot, result, footholds=None, ticks=None):
        self.robot, self.result, self.footholds = robot, result, footholds
        s = SUPERSAMPLE
        self.scale = PX_PER_M * s
        self.width = int(round((VIEW_X[1] - VIEW_X[0]) * PX_PER_M)) * s
        self.scene_height = int(round((VIEW_Z[1] - VIEW_Z[0]) * PX_PER_M)) * s
        self.height = self.scene_height + (TITLE_PX + AXIS_PX) * s
        self.font = _font(11 * s)
        self.step_of_tick = result.step_of_tick()
        ticks = np.arange(len(result.t)) if ticks is None else np.asarray(ticks)
        hips = np.array([self._hip_x(k) for k in ticks])
        self.strip_left = float(hips.min() + VIEW_X[0]) - 0.05
        span = float(hips.max() - hips.min()) + (VIEW_X[1] - VIEW_X[0]) + 0.1
        self.strip = self._background(int(np.ceil(span * self.scale)))

    def _hip_x(self, k: int) -> float:
        return float(self.robot.points(self.result.q[k])["hip"][0] + self.result.stance_x[k])

    def _px(self, x, z, left: float) -> tuple[float, float]:
        """Pixel of world point (x, z) m in an image whose left edge is at x = left."""
        return ((x - left) * self.scale,
                TITLE_PX * SUPERSAMPLE + (VIEW_Z[1] - z) * self.scale)

    def _background(self, width: int) -> Image.Image:
        """The strip behind every frame, `width` px from x = strip_left: the ground (dotted
        with the footholds as pillars 0.08 m deep, or solid), the x axis every 0.5 m."""
        s, left = SUPERSAMPLE, self.strip_left
        image = Image.new("RGB", (width, self.height), WHITE)
        draw = ImageDraw.Draw(image)
        ground = self._px(left, 0.0, left)[1]
        if self.footholds:
            for x in range(0, width, 6 * s):
                draw.line([(x, ground), (x + 2 * s, ground)], fill=COLOURS["dots"], width=s)
            for x0, x1 in self.footholds:
                (a, top), (b, bottom) = self._px(x0, 0.0, left), self._px(x1, -0.08, left)
                draw.rectangle([a, top, b, bottom], fill=COLOURS["foothold"])
        else:
            draw.line([(0, ground), (width, ground)], fill=COLOURS["ground"],
                      width=int(1.5 * s))
        axis = self.scene_height + TITLE_PX * s
        draw.line([(0, axis), (width, axis)], fill=COLOURS["text"], width=s)
        for x in np.arange(np.ceil(left / 0.5) * 0.5, left + width / self.scale, 0.5):
            px = self._px(x, 0.0, left)[0]
            draw.line([(px, axis), (px, axis + 3 * s)], fill=COLOURS["text"], width=s)
            draw.text((px, axis + 4 * s), f"{x:.1f}", fill=COLOURS["text"], font=self.font,
                      anchor="mt")
        return image

    def frame(self, k: int) -> Image.Image:
        """Tick k's frame, mapped onto `PALETTE` ("P" image)."""
        s, result = SUPERSAMPLE, self.result
        offset = np.array([result.stance_x[k], 0.0])
        points = {name: p + offset for name, p in self.robot.points(result.q[k]).items()}
        shift = int(round((points["hip"][0] + VIEW_X[0] - self.strip_left) * self.scale))
        left = self.strip_left + shift / self.scale  # (the camera moves by whole pixels)
        image = self.strip.crop((shift, 0, shift + self.width, self.height))
        draw = ImageDraw.Draw(image)
        for names, part in CHAINS:
            xy = [self._px(*points[n], left) for n in names]
            draw.line(xy, fill=COLOURS[part], width=int(2.5 * s), joint="curve")
            for x, z in (xy[0], xy[-1]):  # round caps
                r = 1.25 * s
                draw.ellipse([x - r, z - r, x + r, z + r], fill=COLOURS[part])
        for x, z in (self._px(*p, left) for p in points.values()):
            r = 2.0 * s
            draw.ellipse([x - r, z - r, x + r, z + r], fill=COLOURS["joint"])
        axis = self.scene_height + TITLE_PX * s
        draw.rectangle([self.width - 40 * s, axis + 2 * s, self.width, self.height],
                       fill=WHITE)  # (room for the unit over the tick labels)
        draw.text((self.width - 3 * s, axis + 4 * s), "x (m)", fill=COLOURS["text"],
                  font=self.font, anchor="rt")
        draw.text((self.width / 2, 3 * s),
                  f"t = {result.t[k]:.2f} s, step {int(self.step_of_tick[k])}",
                  fill=COLOURS["text"], font=self.font, anchor="mt")
        return image.reduce(s).quantize(palette=PALETTE, dither=Image.Dither.NONE)


def frame_ticks(t: np.ndarray, speed: float = GIF_SPEED,
                max_frames: int = GIF_MAX_FRAMES) -> np.ndarray:
    """The tick index of each frame: one every speed * `GIF_FRAME_S` s of walk time (t: the
    ticks' times, s), at most max_frames."""
    ticks = np.searchsorted(t, np.arange(t[0], t[-1], speed * GIF_FRAME_S))[:max_frames]
    return ticks if ticks.size else np.zeros(1, dtype=int)  # (a walk of one tick: one frame)


def animate_walk(robot, result, path, footholds=None, stop=None) -> Path:
    """An animated GIF of the walk (world coordinates, camera following the hip, the
    footholds [(x_start, x_end)] m as pillars), played `GIF_SPEED` times faster than real
    time, a frame every `GIF_FRAME_S` s (about 0.5 MB for 30 steps). stop: callable() ->
    bool, asked before every frame: True abandons the GIF (`FiguresStopped`; nothing is
    written)."""
    ticks = frame_ticks(result.t)
    drawer = FrameDrawer(robot, result, footholds, ticks)
    frames = []
    for k in ticks:
        if stop is not None and stop():
            raise FiguresStopped
        frames.append(drawer.frame(int(k)))
    path = Path(path)
    frames[0].save(path, save_all=True, append_images=frames[1:],
                   duration=int(round(1000 * GIF_FRAME_S)), loop=0)
    return path
