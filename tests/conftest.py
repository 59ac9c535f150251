"""Shared test setup: headless backends, before anything imports matplotlib or mujoco."""

import ctypes.util
import os

os.environ.setdefault("MPLBACKEND", "Agg")
# mujoco raises at import when MUJOCO_GL names a backend whose library is missing: use OSMesa
# where it is installed (rendering tests run), otherwise no GL at all (rendering tests skip).
if "MUJOCO_GL" not in os.environ:
    os.environ["MUJOCO_GL"] = "osmesa" if ctypes.util.find_library("OSMesa") else "disable"
