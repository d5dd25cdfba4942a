"""Reading checkpoint files safely: ``torch.load(weights_only=True)`` and one-line errors.

Every checkpoint in perception/ (detector weights, training ``last.pt``, baselines, local backbone
weights) is read through :func:`safe_load`: only tensors and plain containers (dict, list, tuple,
str, numbers, None) are accepted, so a tampered file cannot run code while loading; it is refused,
as is a truncated, empty or corrupt file, with a :class:`CheckpointError` naming the file.
"""

from __future__ import annotations

import pickle
import re
import warnings
from pathlib import Path

import torch


class CheckpointError(ValueError):
    """A weights file that is unreadable, unsafe, or of another format, version or preset."""

    bad_input = True    # the command line prints it as one line, exit status 2


def safe_load(p: Path) -> object:
    """``torch.load(weights_only=True)``: tensors and plain containers only, no code runs.

    A file that holds other pickled objects (a tampered checkpoint), or that is truncated, empty
    or not a torch file, raises :class:`CheckpointError` with a one-line message naming the file."""
    try:
        with warnings.catch_warnings():  # e.g. "Detected pickle protocol 4": the error says it all
            warnings.simplefilter("ignore")
            return torch.load(p, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        m = re.search(r"GLOBAL (\S+)", str(e))
        if m:
            raise CheckpointError(f"{p}: refused: the file holds a pickled object ({m.group(1)}), "
                                  "expected only tensors and plain containers (a tampered or "
                                  "foreign checkpoint; loading it could run arbitrary code)") from None
        raise CheckpointError(f"{p} is not a readable torch checkpoint (corrupt or not a torch "
                              "file)") from None
    except (FileNotFoundError, IsADirectoryError, PermissionError):
        raise
    except Exception as e:  # noqa: BLE001 - any other failure to read is a bad file
        raise CheckpointError(f"{p} is not a readable torch checkpoint (truncated or corrupt file, "
                              f"{type(e).__name__})") from None
