"""The conversion layer's exception: what was wrong, where (file, frame, topic), and how to fix it."""

from lerobot_depth_wm.common.errors import DepthWMError


class ConversionError(DepthWMError, ValueError):
    """A source log cannot be converted as it is (bad file, missing topic, broken stamps, existing output)."""
