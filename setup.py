"""Compiled kernels (pyproject.toml holds everything else): plain C against the CPython
API (buffers in, no numpy headers), one kernel a file, built at install or with
``python setup.py build_ext --inplace`` (``make`` does it)."""

from setuptools import Extension, setup

setup(
    ext_modules=[
        # a hand's lowest point over its pieces (graspdb/grippers/lowest.py);
        # -ffp-contract=off: the same bits as the numpy version
        Extension(
            "graspdb.grippers._lowest",
            ["graspdb/grippers/_lowest.c"],
            extra_compile_args=["-O2", "-ffp-contract=off"],
        ),
        # the damped-least-squares IK descent of a revolute chain (planner/world/ik.py)
        Extension(
            "planner.world._ik_dls",
            ["planner/world/_ik_dls.c"],
            extra_compile_args=["-O2", "-ffp-contract=off"],
        ),
        # the sphere first pass of batched collision checks (planner/world/batch_check.py)
        Extension(
            "planner.world._sphere_pass",
            ["planner/world/sphere_pass.c"],
            extra_compile_args=["-O3", "-fno-math-errno"],
        ),
    ]
)
