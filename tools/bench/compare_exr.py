#!/usr/bin/env python3
"""Compare two RGB EXR images the way epbr's accuracy tables do.

    python3 tools/bench/compare_exr.py IMAGE.exr REFERENCE.exr

Prints the PSNR of the tonemapped images (sRGB of clamp(k·x), k = 0.8 / the 99th percentile
of the reference's luminance: epbr_core::metrics::psnr_tonemapped) and the largest and mean
relative difference |a − b| / max(|b|, 1e-3). Needs `pip install openexr numpy`."""
import sys

import numpy as np
import OpenEXR


def load(path):
    channels = OpenEXR.File(path).parts[0].channels
    if "RGB" in channels:
        return np.array(channels["RGB"].pixels, dtype=np.float64)
    return np.stack([np.array(channels[k].pixels, dtype=np.float64) for k in "RGB"], -1)


def srgb(x):
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def psnr_tonemapped(image, reference):
    lum = (0.2126 * reference[..., 0] + 0.7152 * reference[..., 1] + 0.0722 * reference[..., 2]).ravel()
    lum = np.sort(lum[np.isfinite(lum)])
    p = lum[int(round((len(lum) - 1) * 0.99))] if len(lum) else 0.0
    k = 0.8 / p if p > 0 else 1.0
    mse = np.mean((srgb(image * k) - srgb(reference * k)) ** 2)
    return np.inf if mse == 0 else -10 * np.log10(mse)


def main():
    a, b = load(sys.argv[1]), load(sys.argv[2])
    if a.shape != b.shape:
        sys.exit(f"{sys.argv[1]} is {a.shape[:-1]}, {sys.argv[2]} is {b.shape[:-1]}")
    rel = np.abs(a - b) / np.maximum(np.abs(b), 1e-3)
    print(f"{psnr_tonemapped(a, b):.2f} dB, max rel {rel.max():.2e}, mean rel {rel.mean():.2e}")


if __name__ == "__main__":
    main()
