"""The VIRDAS-ROS exception family: one base class, one subclass per subsystem."""


class VirdasError(Exception):
    """Base of every error VIRDAS-ROS raises on purpose.

    The message says what was wrong, where, and what was expected, so that a
    command line can print it as one line without a traceback.
    """


class InputError(VirdasError):
    """A value given at a boundary (array, message field, parameter) is malformed."""


class SceneError(VirdasError):
    """A scene or assembly file is malformed or names something that does not exist."""


class ConstraintError(VirdasError):
    """An assembly constraint is malformed (unknown type, unknown feature, bad geometry)."""


class StiffnessError(VirdasError):
    """The stiffness controller's inputs or experience table are malformed."""


class PhysicsError(VirdasError):
    """The physics engine was given something it cannot simulate."""


class CadError(VirdasError):
    """A CAD file (STEP) cannot be read or holds no usable solid part."""


class BagError(VirdasError):
    """An MCAP recording cannot be read or written."""
