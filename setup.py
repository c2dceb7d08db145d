"""Builds the Python extensions from the same C files as the firmware core:

- nervo._nvcore, the core's bindings;
- nervo._nvepisode, the evaluators' episode loop (sim/kernel/), which links MuJoCo's C API
  from the installed mujoco wheel (its include/ and libmujoco.so.<version>, found through the
  mujoco package at build time, with an rpath to the wheel's directory) and reads numpy's
  headers. Build it with the environment's own mujoco and numpy (`make ext`, or
  `pip install --no-build-isolation -e .`): a build-isolated mujoco would be deleted after the
  build. Without mujoco or numpy at build time it is skipped, and the evaluators run their
  Python loops (sim/evaluator/episode_kernel.py says so).
"""
import glob
import os
import sys

from setuptools import Extension, setup

core_sources = sorted(glob.glob("firmware/core/*.c"))
binding_sources = sorted(glob.glob("firmware/bindings/python/*.c"))
# the firmware app's servo unit conversions, which the bindings expose for the simulator's checks
app_sources = ["firmware/app/nv_servo_map.c"]
WARN = ["-Wall", "-Wextra", "-Werror", "-Wno-missing-field-initializers"]

ext_modules = [
    Extension(
        "nervo._nvcore",
        sources=binding_sources + core_sources + app_sources,
        include_dirs=["firmware/core", "firmware/hal", "firmware/app"],
        extra_compile_args=["-std=c11", "-O2"] + WARN,
    )
]


def episode_extension():
    """nervo._nvepisode against the installed mujoco wheel, or None without mujoco/numpy."""
    try:
        import mujoco
        import numpy
    except ImportError as exc:
        print(f"setup.py: not building nervo._nvepisode ({exc})", file=sys.stderr)
        return None
    wheel = os.path.dirname(mujoco.__file__)
    lib = os.path.join(wheel, f"libmujoco.so.{mujoco.__version__}")
    if not os.path.exists(lib):
        found = sorted(glob.glob(os.path.join(wheel, "libmujoco.so*")))
        if not found:
            print(f"setup.py: no libmujoco.so in {wheel}; not building nervo._nvepisode",
                  file=sys.stderr)
            return None
        lib = found[-1]
    return Extension(
        "nervo._nvepisode",
        sources=sorted(glob.glob("sim/kernel/*.c")) + core_sources + app_sources,
        include_dirs=["sim/kernel", "firmware/core", "firmware/hal", "firmware/app",
                      os.path.join(wheel, "include"), numpy.get_include()],
        # -ffp-contract=off: no fused multiply-add, so the C does numpy's arithmetic exactly
        extra_compile_args=["-std=c11", "-O2", "-ffp-contract=off", "-fno-fast-math"] + WARN,
        extra_link_args=[lib, f"-Wl,-rpath,{wheel}"],
    )


episode = episode_extension()
if episode is not None:
    ext_modules.append(episode)

setup(ext_modules=ext_modules)
