"""The compiled kernels (pyproject.toml holds everything else): plain C against the
CPython API (buffers in, no numpy headers), built at install or with
``python setup.py build_ext --inplace``."""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "planner.world._sphere_pass",
            ["planner/world/sphere_pass.c"],
            extra_compile_args=["-O3", "-fno-math-errno"],
        ),
    ]
)
