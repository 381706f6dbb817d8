#!/usr/bin/env python3
"""Upscale a channel folder to WIDTHxHEIGHT (nearest texel), for memory and cost figures
at sizes the shared scenes do not come in.

    python3 tools/bench/upscale_scene.py SRC_FOLDER DST_FOLDER WIDTH HEIGHT

Needs `pip install openexr numpy`. Every channel EXR (not beauty*) is resampled; the
probe files are copied; camera.json gets the new size (same vertical field of view)."""
import json
import os
import shutil
import sys

import numpy as np
import OpenEXR


def main():
    src, dst, width, height = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
    os.makedirs(dst, exist_ok=True)
    for name in sorted(os.listdir(src)):
        path = os.path.join(src, name)
        if name.startswith("environment"):
            shutil.copy(path, dst)
            continue
        if not name.endswith(".exr") or name.startswith("beauty"):
            continue
        channels = {}
        for key, ch in OpenEXR.File(path).parts[0].channels.items():
            v = np.array(ch.pixels)
            h, w = v.shape[:2]
            rows, cols = np.arange(height) * h // height, np.arange(width) * w // width
            channels[key] = np.ascontiguousarray(v[rows][:, cols])
        header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
        OpenEXR.File(header, channels).write(os.path.join(dst, name))
    camera = json.load(open(os.path.join(src, "camera.json")))
    camera["width"], camera["height"] = width, height
    json.dump(camera, open(os.path.join(dst, "camera.json"), "w"), indent=1)


if __name__ == "__main__":
    main()
