"""rigval: accuracy validation and metrology reports for multi-camera 6-DOF rigs."""

__version__ = "0.1.0"
