"""One exception type per layer; the CLI prints their message as `ERROR: ...` and exits 1."""


class DepthWMError(Exception):
    """Base class: an error a user can act on (the message says what was wrong, where, and the fix)."""


class ConfigError(DepthWMError):
    """A configuration value or a dataset feature does not fit the policy.

    Deliberately not a ValueError: draccus (LeRobot's config parser) replaces a TypeError or ValueError raised
    while building a config by "Couldn't instantiate class ...", but passes any other exception's message on,
    so `lerobot-train --policy.image_size=60` shows the config's own reason.
    """


class BatchError(DepthWMError, ValueError):
    """A training or inference batch is malformed (missing key, wrong shape, NaN/inf)."""


class CheckpointError(DepthWMError):
    """A checkpoint is missing, foreign, pickled, or does not match the expected architecture."""


class HubError(DepthWMError):
    """A Hub push or pull failed (offline, unauthorised, missing repo or revision)."""


def show_uncaught_as_one_line() -> None:
    """Print an uncaught DepthWMError as `ERROR: <message>` (exit status 1) instead of a traceback.

    For LeRobot's own commands (`lerobot-train`, ...), which import the plugin but have no handler for its
    errors; every other exception keeps the default report. Idempotent.
    """
    import sys

    previous = sys.excepthook
    if getattr(previous, "shows_depth_wm_errors", False):
        return

    def hook(exc_type, exc, tb):
        if issubclass(exc_type, DepthWMError):
            end_progress_lines()
            print(f"ERROR: {exc}", file=sys.stderr)
        else:
            previous(exc_type, exc, tb)

    hook.shows_depth_wm_errors = True
    sys.excepthook = hook


def end_progress_lines() -> None:
    """Close every open tqdm progress bar, so that what is printed next (an `ERROR: ...` line) starts a
    line of its own instead of running on after a half-drawn bar. A closed bar ends its line ("\n", or
    "\r" after clearing itself)."""
    import contextlib
    import sys

    std = sys.modules.get("tqdm.std")
    if std is None:  # no bar was ever made
        return
    for bar in list(getattr(std.tqdm, "_instances", ())):
        with contextlib.suppress(Exception):
            bar.close()
