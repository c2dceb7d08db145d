"""Builds nervo._nvcore, the Python extension, from the same C files as the firmware core."""
import glob

from setuptools import Extension, setup

core_sources = sorted(glob.glob("firmware/core/*.c"))
binding_sources = sorted(glob.glob("firmware/bindings/python/*.c"))
# the firmware app's servo unit conversions, which the bindings expose for the simulator's checks
app_sources = ["firmware/app/nv_servo_map.c"]

setup(
    ext_modules=[
        Extension(
            "nervo._nvcore",
            sources=binding_sources + core_sources + app_sources,
            include_dirs=["firmware/core", "firmware/hal", "firmware/app"],
            extra_compile_args=["-std=c11", "-O2", "-Wall", "-Wextra", "-Werror",
                                "-Wno-missing-field-initializers"],
        )
    ]
)
