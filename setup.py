"""The one compiled part of vilrt: the seqlock helper (metadata lives in pyproject.toml)."""

from setuptools import Extension, setup

setup(ext_modules=[Extension("vilrt.shm._seqlock", ["vilrt/shm/_seqlock.c"], extra_compile_args=["-O2", "-std=c11"])])
