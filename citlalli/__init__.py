"""citlalli: a physics-based spacecraft attitude simulator with a star-tracker plugin.

Packages
--------
citlalli.rotations
    Quaternion and frame helpers shared by every package (conventions in ``docs/conventions.md``).
citlalli.sim
    The world: MuJoCo rigid-body dynamics, orbit, environment, disturbances, IMU, wheels.
citlalli.startracker
    The star tracker: catalogue, camera, renderer and (later) identification. No MuJoCo.
citlalli.estimators
    Attitude estimators.
citlalli.scenarios
    The application: scenarios, runner, command-line interface.
"""

__version__ = "0.1.0"
