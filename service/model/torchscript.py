"""The one place TorchScript files are read or written.

``torch.jit`` warns on every call that TorchScript is deprecated in favour of
``torch.export``. The store still serves TorchScript (the format the deployment
contract names), so exactly that message is silenced here, once, and every other
warning from loading or scripting still reaches the caller.
"""

from __future__ import annotations

import io
import warnings
from pathlib import Path

import torch

_DEPRECATION = r"`torch\.jit\.(load|script)` is deprecated"


def load(source: Path | io.BytesIO) -> torch.jit.ScriptModule:
    """Load a TorchScript module (a file, or bytes already read and checked) onto the CPU
    in eval mode."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=_DEPRECATION, category=DeprecationWarning)
        module = torch.jit.load(source if isinstance(source, io.BytesIO) else str(source), map_location="cpu")
    module.eval()
    return module


def script(module: torch.nn.Module) -> torch.jit.ScriptModule:
    """Script a module for export (training code only)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=_DEPRECATION, category=DeprecationWarning)
        return torch.jit.script(module)
