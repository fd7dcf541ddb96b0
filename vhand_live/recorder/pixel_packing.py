"""Pixel packing for the recorder's PNGs: RGBA pixels to RGB bytes, depth to millimetres.

numba kernels, kept apart so that the encoder processes (which only encode packed arrays) start
without importing numba.

They release the GIL (``nogil``): the writer threads run them while the GL thread renders.
"""

from __future__ import annotations

import sys

import numba
import numpy as np
from numpy.typing import NDArray

from vhand_live.kernel_cache import guard_kernel_cache

guard_kernel_cache()  # before any kernel of this module loads from numba's cache

_LITTLE_ENDIAN = sys.byteorder == "little"


@numba.njit(cache=True, nogil=True)
def pack_rgba_pixels(pixels: NDArray[np.uint32], out: NDArray[np.uint8]) -> None:
    # One 32-bit load per pixel; the byte order of R, G, B in it is the machine's.
    little = _LITTLE_ENDIAN
    for r in range(pixels.shape[0]):
        for c in range(pixels.shape[1]):
            p = pixels[r, c]
            if little:
                out[r, c, 0] = p & 0xFF
                out[r, c, 1] = (p >> 8) & 0xFF
                out[r, c, 2] = (p >> 16) & 0xFF
            else:
                out[r, c, 0] = (p >> 24) & 0xFF
                out[r, c, 1] = (p >> 16) & 0xFF
                out[r, c, 2] = (p >> 8) & 0xFF


@numba.njit(cache=True, nogil=True)
def depth_to_mm_kernel(
    depth_m: NDArray[np.float32], out: NDArray[np.uint16], scale_mm_per_m: float, max_mm: int
) -> None:
    # One pass instead of numpy's several temporaries (bench/png.py compares the two).
    # The encoding's constants come from png.py, the module that owns the depth format.
    for r in range(depth_m.shape[0]):
        for c in range(depth_m.shape[1]):
            mm = depth_m[r, c] * scale_mm_per_m + 0.5
            out[r, c] = np.uint16(mm) if 0.5 < mm < max_mm + 0.5 else 0


@numba.njit(cache=True, nogil=True)
def rgb_into_rgba(rgb: NDArray[np.uint8], out: NDArray[np.uint8], alpha: int) -> None:
    # numpy's strided copy into three of four channels costs ~2.6 ms for 640x480; this ~0.3
    for r in range(rgb.shape[0]):
        for c in range(rgb.shape[1]):
            out[r, c, 0] = rgb[r, c, 0]
            out[r, c, 1] = rgb[r, c, 1]
            out[r, c, 2] = rgb[r, c, 2]
            out[r, c, 3] = alpha
