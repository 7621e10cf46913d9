"""The import paths of 0.1.0, kept working through 0.2.x (CHANGELOG.md lists every move).

0.2.0 moved the flat modules into role folders. A script that still writes `import lerobot_depth_wm.export` or
`from lerobot_depth_wm.hub import push_pretrained` gets the same objects as before and one FutureWarning that
names the new path. The old paths go in `REMOVED_IN`.

The old modules are thin stand-ins: each one reads its names from the module it moved to, on first use, so the
new module is the only one that is ever run, and a stand-in is never imported by the package itself.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
import types
import warnings

REMOVED_IN = "0.3.0"

MOVED_MODULES = {  # 0.1.0 module -> the module that holds its names now
    "lerobot_depth_wm.aoti_export": "lerobot_depth_wm.deploy.aoti_export",
    "lerobot_depth_wm.arg_types": "lerobot_depth_wm.common.arg_types",
    "lerobot_depth_wm.dataset_hub": "lerobot_depth_wm.hub.datasets",
    "lerobot_depth_wm.distributed": "lerobot_depth_wm.common.distributed",
    "lerobot_depth_wm.errors": "lerobot_depth_wm.common.errors",
    "lerobot_depth_wm.export": "lerobot_depth_wm.deploy.export",
    "lerobot_depth_wm.hub_access": "lerobot_depth_wm.hub.access",
    "lerobot_depth_wm.integrity": "dataset_conversion.integrity",
    "lerobot_depth_wm.json_default": "lerobot_depth_wm.common.json_default",
    "lerobot_depth_wm.model_card": "lerobot_depth_wm.hub.model_card",
    "lerobot_depth_wm.model_repo": "lerobot_depth_wm.hub.model_repo",
    "lerobot_depth_wm.onnx_export": "lerobot_depth_wm.deploy.onnx_export",
    "lerobot_depth_wm.planning": "lerobot_depth_wm.model.planner",
    "lerobot_depth_wm.pretrained_files": "lerobot_depth_wm.common.pretrained_files",
    "lerobot_depth_wm.safe_write": "lerobot_depth_wm.common.safe_write",
    "lerobot_depth_wm.streaming": "lerobot_depth_wm.train.streaming",
    "lerobot_depth_wm.video_backend": "lerobot_depth_wm.common.video_backend",
    # old modules whose names are packages now: their names are served by the package's __getattr__
    "lerobot_depth_wm.hub": "lerobot_depth_wm.hub.push_pull",
    "lerobot_depth_wm.deploy": "lerobot_depth_wm.deploy.compiled_step",
}

MOVED_NAMES = {  # (0.1.0 module, name) -> its module now, for names that did not go where their module went
    ("lerobot_depth_wm.model_card", "card_metrics"): "lerobot_depth_wm.hub.card_metrics",
    ("lerobot_depth_wm.model_card", "load_results"): "lerobot_depth_wm.hub.card_metrics",
}
NOW_PACKAGES = {  # old modules whose names are packages now -> the public names 0.1.0 defined in them
    "lerobot_depth_wm.hub": ("stage_checkpoint", "push_pretrained", "pull_pretrained", "configure_push_parser",
                             "run_push", "configure_pull_parser", "run_pull"),
    "lerobot_depth_wm.deploy": ("PRECISIONS", "TOLERANCE", "max_abs_diff", "CastFrameStep", "DeployedStep",
                                "frozen_weights", "cpp_compiler_problem", "resolve_precision", "deployable_module",
                                "compiled_frame_step", "check_against_fp32"),
}

# the import machinery's own frames and this file's, so that a warning points at the user's import line
_SKIP = ("<frozen importlib", __file__)


def _warn(old: str, new: str) -> None:
    warnings.warn(f"{old} moved to {new} in 0.2.0; the old path works until {REMOVED_IN}.", FutureWarning,
                  skip_file_prefixes=_SKIP)


def old_name(old_module: str, name: str):
    """`old_module.name` as 0.1.0 had it: the object from where it lives now (AttributeError if there is none)."""
    if not name.startswith("__"):
        module = importlib.import_module(MOVED_NAMES.get((old_module, name), MOVED_MODULES[old_module]))
        if hasattr(module, name):
            return getattr(module, name)
    raise AttributeError(f"module {old_module!r} has no attribute {name!r}")


def package_getattr(package: str):
    """A `__getattr__` for a package whose name was a module in 0.1.0 (hub, deploy): that module's public names,
    each with a FutureWarning; anything else is an AttributeError, so `from package import submodule` imports
    the submodule as usual."""
    new = MOVED_MODULES[package]

    def __getattr__(name: str):
        if name not in NOW_PACKAGES[package]:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = old_name(package, name)
        _warn(f"{package}.{name}", f"{new}.{name}")
        return value

    return __getattr__


class _StandIn(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Finds an old module path that no file answers any more and makes it a stand-in of its new module."""

    def find_spec(self, fullname, path=None, target=None):
        if fullname in MOVED_MODULES and fullname not in NOW_PACKAGES:
            return importlib.util.spec_from_loader(fullname, self)
        return None

    def create_module(self, spec):
        return types.ModuleType(spec.name, f"Moved to {MOVED_MODULES[spec.name]} (lerobot_depth_wm.common.moved).")

    def exec_module(self, module):
        old = module.__name__
        _warn(old, MOVED_MODULES[old])
        module.__getattr__ = lambda name: old_name(old, name)
        module.__dir__ = lambda: sorted(dir(importlib.import_module(MOVED_MODULES[old])))


def install() -> None:
    """Serve the old module paths (idempotent). Called when the package is imported."""
    if not any(isinstance(finder, _StandIn) for finder in sys.meta_path):
        sys.meta_path.append(_StandIn())
