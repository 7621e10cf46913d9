"""0.1.0's import paths still work through 0.2.x: each old module gives the objects of the module it moved to,
with one FutureWarning naming the new path (lerobot_depth_wm/common/moved.py, CHANGELOG.md)."""

import importlib
import subprocess
import sys
import warnings

import pytest

from lerobot_depth_wm.common.moved import MOVED_MODULES, NOW_PACKAGES


@pytest.mark.parametrize("old", sorted(set(MOVED_MODULES) - set(NOW_PACKAGES)))
def test_an_old_module_path_imports_the_moved_module_s_objects_with_a_warning(old):
    new = importlib.import_module(MOVED_MODULES[old])
    public = [n for n in vars(new) if not n.startswith("_") and getattr(vars(new)[n], "__module__", None) == new.__name__]
    assert public, f"{new.__name__} defines no public function or class to compare"
    sys.modules.pop(old, None)
    with pytest.warns(FutureWarning, match=rf"{old} moved to {MOVED_MODULES[old]} in 0\.2\.0"):
        stand_in = importlib.import_module(old)
    for name in public:
        assert getattr(stand_in, name) is getattr(new, name)
    with pytest.raises(AttributeError, match="has no attribute 'not_a_name'"):
        stand_in.not_a_name


def test_the_two_paths_named_in_the_docs_work_as_0_1_0_scripts_wrote_them():
    """A fresh interpreter, as a user's script: `from lerobot_depth_wm.export import ...`, `from
    lerobot_depth_wm.hub import ...` and `lerobot_depth_wm.deploy.compiled_frame_step` give today's objects."""
    script = (
        "import warnings; warnings.simplefilter('error', FutureWarning)\n"
        "from lerobot_depth_wm.deploy import export as new_export\n"
        "from lerobot_depth_wm.hub import push_pull\n"
        "from lerobot_depth_wm.deploy import compiled_step\n"
        "for line in ('from lerobot_depth_wm.export import export_checkpoint',\n"
        "             'from lerobot_depth_wm.hub import push_pretrained, pull_pretrained',\n"
        "             'from lerobot_depth_wm.deploy import compiled_frame_step',\n"
        "             'from lerobot_depth_wm.model_card import card_metrics'):\n"
        "    try:\n"
        "        exec(line)\n"
        "    except FutureWarning as w:\n"
        "        print(w)\n"
        "warnings.simplefilter('ignore', FutureWarning)\n"
        "from lerobot_depth_wm.export import export_checkpoint\n"
        "from lerobot_depth_wm.hub import push_pretrained, pull_pretrained\n"
        "from lerobot_depth_wm.deploy import compiled_frame_step\n"
        "from lerobot_depth_wm.model_card import card_metrics\n"
        "from lerobot_depth_wm.hub import card_metrics as cm\n"
        "assert export_checkpoint is new_export.export_checkpoint\n"
        "assert (push_pretrained, pull_pretrained) == (push_pull.push_pretrained, push_pull.pull_pretrained)\n"
        "assert compiled_frame_step is compiled_step.compiled_frame_step\n"
        "assert card_metrics is cm.card_metrics\n"
        "print('same objects')\n"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True).stdout
    assert out.splitlines() == [
        "lerobot_depth_wm.export moved to lerobot_depth_wm.deploy.export in 0.2.0; the old path works until 0.3.0.",
        "lerobot_depth_wm.hub.push_pretrained moved to lerobot_depth_wm.hub.push_pull.push_pretrained in 0.2.0; "
        "the old path works until 0.3.0.",
        "lerobot_depth_wm.deploy.compiled_frame_step moved to lerobot_depth_wm.deploy.compiled_step.compiled_frame_step "
        "in 0.2.0; the old path works until 0.3.0.",
        "lerobot_depth_wm.model_card moved to lerobot_depth_wm.hub.model_card in 0.2.0; the old path works until 0.3.0.",
        "same objects",
    ]


def test_the_package_s_own_submodules_import_without_a_warning():
    """The new paths never go through the stand-ins (warnings as errors while importing every module)."""
    import pkgutil

    import lerobot_depth_wm

    with warnings.catch_warnings():
        warnings.simplefilter("error", FutureWarning)
        for info in pkgutil.walk_packages(lerobot_depth_wm.__path__, "lerobot_depth_wm."):
            importlib.import_module(info.name)
    code = ("import types\n"
            "from lerobot_depth_wm.hub import card_metrics\n"  # a submodule, and a function of 0.1.0's hub.py
            "from lerobot_depth_wm.deploy import steps\n"
            "assert isinstance(card_metrics, types.ModuleType) and isinstance(steps, types.ModuleType)\n")
    subprocess.run([sys.executable, "-W", "error::FutureWarning", "-c", code], check=True)  # a fresh interpreter
