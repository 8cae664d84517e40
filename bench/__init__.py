import cli  # noqa: F401  (its BLAS thread default, before anything loads numpy)
