"""The one place TorchScript files are read or written.

``torch.jit`` warns on every call that TorchScript is deprecated in favour of
``torch.export``. The store still serves TorchScript (the format the deployment
contract names), so exactly that message is silenced here, once, and every other
warning from loading or scripting still reaches the caller.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import torch

_DEPRECATION = r"`torch\.jit\.(load|script)` is deprecated"


def load(path: Path) -> torch.jit.ScriptModule:
    """Load a TorchScript module onto the CPU in eval mode."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=_DEPRECATION, category=DeprecationWarning)
        module = torch.jit.load(str(path), map_location="cpu")
    module.eval()
    return module


def script(module: torch.nn.Module) -> torch.jit.ScriptModule:
    """Script a module for export (training code only)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=_DEPRECATION, category=DeprecationWarning)
        return torch.jit.script(module)
