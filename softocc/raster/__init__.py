"""The numba kernels of the software backend: transform, clip, setup, fragment, draw.

Their on-disk cache lives outside the package, one folder per version of the kernel
sources (``softocc.kernel_cache``).
"""
