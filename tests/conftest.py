"""Shared test setup: headless backends, before anything imports matplotlib or mujoco."""

import ctypes.util
import os

os.environ.setdefault("MPLBACKEND", "Agg")
# mujoco raises at import when MUJOCO_GL names a backend whose library is missing: use OSMesa
# where it is installed (rendering tests run), otherwise no GL at all (rendering tests skip).
if "MUJOCO_GL" not in os.environ:
    os.environ["MUJOCO_GL"] = "osmesa" if ctypes.util.find_library("OSMesa") else "disable"

# CI runs the property tests derandomised (a fixed example sequence), so a run cannot fail by chance;
# locally they explore new examples each run. `pytest --hypothesis-seed=N` still picks a seed.
from hypothesis import settings  # noqa: E402

settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
settings.register_profile("dev", deadline=None)
settings.load_profile("ci" if os.environ.get("CI") else "dev")
