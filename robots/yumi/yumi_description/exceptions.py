"""Errors raised by yumi_description."""


class YumiDescriptionError(Exception):
    """Base class of the errors of yumi_description."""


class ConfigNotFoundError(YumiDescriptionError):
    """A config file that robots/yumi/config does not hold."""


class UnknownFrameError(YumiDescriptionError, KeyError):
    """A frame name the YuMi model does not have."""


class ConfigurationError(YumiDescriptionError, ValueError):
    """A joint configuration of the wrong size, with NaN, or with values of the wrong length."""
