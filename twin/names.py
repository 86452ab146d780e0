"""Every MJCF name the twin's code uses, in one place (models/truck.xml and twin/scene.py).

Wheels are indexed rl, rr, fl, fr (rear/front, left/right).  The stunt side is the RIGHT
side: the truck balances on tyre_rr and tyre_fr, the training wheel is on the right.
"""

from __future__ import annotations

WHEELS: tuple[str, ...] = ("rl", "rr", "fl", "fr")
STUNT_SIDE_WHEELS: tuple[str, ...] = ("rr", "fr")  # right side: stays on the ground
LIFT_SIDE_WHEELS: tuple[str, ...] = ("rl", "fl")  # left side: lifts off

# bodies
CHASSIS = "chassis"
KNUCKLE_FL = "knuckle_fl"
KNUCKLE_FR = "knuckle_fr"


def wheel_body(w: str) -> str:
    return f"wheel_{w}"


# joints
CHASSIS_FREE = "chassis_free"
STEER_FL = "steer_fl"
STEER_FR = "steer_fr"  # the servo-driven, bicycle-equivalent steer joint (stunt side)


def wheel_joint(w: str) -> str:
    return f"wheel_{w}_spin"


# geoms
CHASSIS_SHELL = "chassis_shell"
TRAINING_WHEEL = "training_wheel"


def tyre(w: str) -> str:
    return f"tyre_{w}"


# sites
IMU = "imu"
C2 = "c2"  # rear contact point on the stunt-side contact line (outer edge of tyre_rr)
C1 = "c1"  # front contact point on the same line (under the steering axis of tyre_fr)

# equality
ACKERMANN = "ackermann"

# actuators
STEER_SERVO = "steer_servo"
DRIVE_RL = "drive_rl"
DRIVE_RR = "drive_rr"

# sensors
IMU_QUAT = "imu_quat"
IMU_GYRO = "imu_gyro"
IMU_ACCEL = "imu_accel"
IMU_VEL = "imu_vel"
STEER_POS = "steer_pos"
TOUCH_TRAINING = "touch_training"
TOUCH_SHELL = "touch_shell"


def encoder(w: str) -> str:
    return f"enc_{w}"


def touch(w: str) -> str:
    return f"touch_{w}"


# scene elements added by twin/scene.py
GROUND = "ground"
OBSTACLES_BODY = "obstacles"
RAMPS_BODY = "ramps"
TOUCH_OBSTACLES = "touch_obstacles"
TOUCH_RAMPS = "touch_ramps"


def obstacle(i: int) -> str:
    return f"obstacle_{i}"


def ramp(i: int) -> str:
    return f"ramp_{i}"


def ramp_mesh(i: int) -> str:
    return f"ramp_mesh_{i}"
