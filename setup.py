"""The one thing pyproject.toml cannot declare stably: walkerd's C extension.

``walkerd.control._replan`` (walkerd/control/_replan.c, issue 13) is the compiled hot path of
a replan. It is built with plain IEEE arithmetic in the order written: no fused multiply-add
(``-ffp-contract=off``, which GCC would otherwise allow on targets that have it, as aarch64
does) and no fast-math, so that its results are the same bits on every call, and on every
build for one architecture. Everything else about the package is in pyproject.toml.
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "walkerd.control._replan",
            sources=["walkerd/control/_replan.c"],
            extra_compile_args=["-O2", "-ffp-contract=off", "-fno-fast-math"],
        )
    ]
)
