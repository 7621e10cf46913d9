"""The project's video decoding backend: PyAV, everywhere.

PyAV's wheels bundle FFmpeg, so they decode on every machine; torchcodec needs system FFmpeg 4-8 shared
libraries and, where they are missing, LeRobot logs a full loader traceback each time it probes for it
before falling back to PyAV. We choose PyAV deliberately (configs set `dataset.video_backend=pyav`, our code
passes it explicitly) and collapse that probe's traceback into one line.
"""

from __future__ import annotations

import logging

DEFAULT_VIDEO_BACKEND = "pyav"

_PROBE_LOGGER = "lerobot.utils.import_utils"


class _OneLineTorchcodecProbe(logging.Filter):
    """Rewrite LeRobot's 'torchcodec is installed but cannot be loaded' traceback as a single line."""

    def filter(self, record: logging.LogRecord) -> bool:
        message = record.getMessage()
        if "torchcodec" in message and "pyav" in message:
            record.msg = "torchcodec cannot be loaded here (no system FFmpeg); decoding video with PyAV."
            record.args = ()
            record.levelno, record.levelname = logging.INFO, "INFO"
        return True


def quiet_torchcodec_probe() -> None:
    logger = logging.getLogger(_PROBE_LOGGER)
    if not any(isinstance(f, _OneLineTorchcodecProbe) for f in logger.filters):
        logger.addFilter(_OneLineTorchcodecProbe())
