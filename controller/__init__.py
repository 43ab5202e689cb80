"""ptnsmc: predefined-time neural sliding-mode control of the NPS AUV II, as FMI components.

The library is written with relative imports only, so that the FMU builder can bundle
it under a private, build-specific package name (see controller/fmi/build.py).
"""
__version__ = "0.1.0"
