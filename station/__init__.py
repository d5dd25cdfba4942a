"""The Drake pick station: the composition root (diagram builder, detector system, command line).

torchvision is imported here, before anything can render: loading it (it pulls in triton's LLVM)
after Drake's VTK renderer has initialised Mesa's software rasteriser crashes the process with a
segmentation fault. Importing it first is harmless and makes every station entry point safe.
"""

import torchvision  # noqa: F401  (import order matters, see above)
