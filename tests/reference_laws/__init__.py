"""The controllers' laws in Python floats: the reference the compiled kernels of ``agents`` match.

Each module is the law as it was written before it was compiled (same operations, same order);
``tests/test_laws_compiled.py`` checks the kernels against them over whole randomized episodes.
"""
