"""Compiled kernels (the rest of the build is pyproject.toml): plain C against the CPython API."""

from setuptools import Extension, setup

setup(
    ext_modules=[
        # IK descents (planner/world/ik.py): one damped-least-squares kernel of a revolute chain
        Extension(
            "planner.world._ik_dls",
            ["planner/world/_ik_dls.c"],
            extra_compile_args=["-O2", "-ffp-contract=off"],
        ),
    ]
)
