"""Numpy-only drawing of KneeFES-v0 frames (fast enough for RecordVideo: no figure per frame)."""

from __future__ import annotations

import math

import numpy as np

WIDTH, HEIGHT = 320, 240
KNEE_XY = (120.0, 80.0)
SHANK_PX = 130.0
THIGH_PX = 100.0
WHITE, GREY, BLUE, BLACK = (255, 255, 255), (170, 170, 170), (30, 90, 200), (40, 40, 40)
QUAD_RED, HAM_GREEN = (210, 60, 40), (40, 150, 70)


class LegRenderer:
    """Side view: thigh horizontal (seated), shank at the knee angle (0 deg = straight out, 90 deg =
    hanging), the reference shank in grey, and one PW bar per muscle (fraction of PW_max)."""

    def __init__(self) -> None:
        yy, xx = np.mgrid[0:HEIGHT, 0:WIDTH]
        self._x = xx.astype(np.float32)
        self._y = yy.astype(np.float32)
        self._frame = np.empty((HEIGHT, WIDTH, 3), np.uint8)

    def _segment(self, x0: float, y0: float, x1: float, y1: float, width_px: float, colour) -> None:
        lo_x, hi_x = int(max(min(x0, x1) - width_px, 0)), int(min(max(x0, x1) + width_px + 1, WIDTH))
        lo_y, hi_y = int(max(min(y0, y1) - width_px, 0)), int(min(max(y0, y1) + width_px + 1, HEIGHT))
        if lo_x >= hi_x or lo_y >= hi_y:
            return
        px, py = self._x[lo_y:hi_y, lo_x:hi_x], self._y[lo_y:hi_y, lo_x:hi_x]
        dx, dy = x1 - x0, y1 - y0
        s = np.clip(((px - x0) * dx + (py - y0) * dy) / max(dx * dx + dy * dy, 1e-9), 0.0, 1.0)
        mask = (px - x0 - s * dx) ** 2 + (py - y0 - s * dy) ** 2 <= width_px**2
        self._frame[lo_y:hi_y, lo_x:hi_x][mask] = colour

    def _bar(self, x0: int, fraction: float, colour) -> None:
        top, bottom = 40, 220
        self._frame[top:bottom, x0:x0 + 24] = GREY
        h = int(round((bottom - top) * min(max(fraction, 0.0), 1.0)))
        if h > 0:
            self._frame[bottom - h:bottom, x0:x0 + 24] = colour

    def draw(self, theta_deg: float, ref_deg: float, pw_q_frac: float, pw_h_frac: float, t_s: float) -> np.ndarray:
        self._frame[:] = WHITE
        kx, ky = KNEE_XY
        self._segment(kx - THIGH_PX, ky, kx, ky, 7, BLACK)
        for angle, width, colour in ((ref_deg, 3, GREY), (theta_deg, 6, BLUE)):
            a = math.radians(angle)
            self._segment(kx, ky, kx + SHANK_PX * math.cos(a), ky + SHANK_PX * math.sin(a), width, colour)
        self._bar(250, pw_q_frac, QUAD_RED)
        self._bar(285, pw_h_frac, HAM_GREEN)
        # time as a progress line along the top edge (no text rendering needed)
        self._frame[4:8, : int(min(t_s / 30.0, 1.0) * WIDTH)] = BLACK
        return self._frame.copy()
