"""Compiled kernels (the rest of the build is pyproject.toml): plain C against the CPython
API (buffers in, no numpy headers), built at install or with
``python setup.py build_ext --inplace``."""

from setuptools import Extension, setup

setup(
    ext_modules=[
        # a hand's lowest point over its pieces (graspdb/grippers/lowest.py)
        Extension(
            "graspdb.grippers._lowest",
            ["graspdb/grippers/_lowest.c"],
            extra_compile_args=["-O2", "-ffp-contract=off"],
        ),
    ]
)
