"""The Drake pick station: the composition root (diagram builder, detector system, command line).

torchvision must be loaded before anything can render: loading it (it pulls in triton's LLVM)
after Drake's VTK renderer has initialised Mesa's software rasteriser crashes the process with a
segmentation fault. Nothing renders without pydrake, so importing this package makes the first
import of pydrake import torchvision first (a one-shot import hook; at once if pydrake is already
loaded). Every station entry point stays safe, and the command line's ``--help``, ``--version``
and argument checks do not wait 3-5 s for torch (they never import pydrake).
"""

import importlib.abc
import sys


class _TorchvisionFirst(importlib.abc.MetaPathFinder):
    """Imports torchvision just before pydrake is first imported, then steps aside."""

    def find_spec(self, name, path=None, target=None):
        if name == "pydrake" or name.startswith("pydrake."):
            _remove_hook()
            import torchvision  # noqa: F401  (import order matters, see above)
        return None             # the ordinary finders import pydrake itself


def _remove_hook() -> None:
    sys.meta_path[:] = [f for f in sys.meta_path if not isinstance(f, _TorchvisionFirst)]


if "pydrake" in sys.modules or "torchvision" in sys.modules:
    import torchvision  # noqa: F401  (import order matters, see above)
elif not any(isinstance(f, _TorchvisionFirst) for f in sys.meta_path):
    sys.meta_path.insert(0, _TorchvisionFirst())
