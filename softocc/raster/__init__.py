"""The numba kernels of the software backend: transform, clip, setup, fragment, draw."""
