"""The MAVLink numbers the links use, named (common.xml), and a MAV_CMD's name for messages.

Named here rather than read from a dialect module so that every module of the links spells
them the same way and none depends on the dialect for a constant.
"""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

MAVMessage = Any  # pymavlink's generated message classes are not usefully typed

# SET_POSITION_TARGET_LOCAL_NED type_mask bits (POSITION_TARGET_TYPEMASK).
_IGNORE_POS = 1 | 2 | 4
_IGNORE_ACC = 64 | 128 | 256
_IGNORE_YAW = 1024
_IGNORE_YAW_RATE = 2048
TYPE_MASK_VELOCITY = _IGNORE_POS | _IGNORE_ACC | _IGNORE_YAW | _IGNORE_YAW_RATE  # 3527
TYPE_MASK_VELOCITY_YAW_RATE = _IGNORE_POS | _IGNORE_ACC | _IGNORE_YAW  # 1479
TYPE_MASK_VELOCITY_YAW = _IGNORE_POS | _IGNORE_ACC | _IGNORE_YAW_RATE  # 2503

MAV_FRAME_LOCAL_NED = 1
MAV_TYPE_GCS = 6
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_ACTIVE = 4
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_UNSUPPORTED = 3
MAV_RESULT_IN_PROGRESS = 5
MAV_LANDED_STATE_UNDEFINED = 0
MAV_LANDED_STATE_ON_GROUND = 1
MAV_SYS_STATUS_PREARM_CHECK = 0x10000000

MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_SET_MESSAGE_INTERVAL = 511

MSG_HEARTBEAT = 0
MSG_SYS_STATUS = 1
MSG_ATTITUDE = 30
MSG_LOCAL_POSITION_NED = 32
MSG_GLOBAL_POSITION_INT = 33
MSG_EXTENDED_SYS_STATE = 245


def command_name(command: int) -> str:
    """``MAV_CMD_NAV_TAKEOFF`` for 22; the number itself if unknown."""
    entry = mavlink2.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else str(command)
