"""Exception hierarchy of regrasp's core code."""


class RegraspError(Exception):
    """Base class of every error raised by regrasp's core code."""


class InvalidInputError(RegraspError, ValueError):
    """A value that is malformed or makes no sense (wrong shape, NaN, out of range)."""


class ModelError(RegraspError):
    """A robot or object model that cannot be built or loaded."""


class KinematicsError(RegraspError):
    """Inverse kinematics that did not converge, or an unknown frame."""
