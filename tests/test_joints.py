"""The joint record: the committed URDF states its limits, and a profile only tightens them."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from balancebot.core.errors import ProfileError
from balancebot.core.profiles import load_robot, robot_with
from balancebot.robot import model as rm
from balancebot.robot.model import ROBOT_JOINTS

PROFILE = load_robot()


def test_the_committed_urdf_states_every_limit_of_the_record():
    root = ET.fromstring(rm.URDF_PATH.read_text(encoding="utf-8"))
    movable = [j for j in root.iter("joint") if j.get("type") != "fixed"]
    assert tuple(j.get("name") for j in movable) == ROBOT_JOINTS.names
    urdf = {
        key: np.array([float(j.find("limit").get(key)) for j in movable])
        for key in ("lower", "upper", "velocity", "effort")
    }
    # the URDF writes 12 significant digits
    np.testing.assert_allclose(urdf["lower"], ROBOT_JOINTS.q_min, rtol=1e-11)
    np.testing.assert_allclose(urdf["upper"], ROBOT_JOINTS.q_max, rtol=1e-11)
    np.testing.assert_allclose(urdf["velocity"], ROBOT_JOINTS.qd_max, rtol=1e-11)
    np.testing.assert_allclose(urdf["effort"], ROBOT_JOINTS.effort_max, rtol=1e-11)


def test_names_count_and_slices():
    assert ROBOT_JOINTS.n == rm.N_JOINTS == len(rm.JOINT_NAMES) == 9
    assert ROBOT_JOINTS.names[rm.BASE] == rm.BASE_JOINTS
    assert ROBOT_JOINTS.names[rm.ARM] == rm.ARM_JOINTS
    assert not ROBOT_JOINTS.q_max.flags.writeable


def test_the_profile_tightens_speeds_and_sets_accelerations():
    joints = ROBOT_JOINTS.within(PROFILE)
    lim = PROFILE.limits
    assert joints.qd_max[rm.BASE].tolist() == [lim.base_speed, lim.base_speed, lim.base_yaw_rate]
    assert (
        joints.qd_max[rm.ARM].tolist()
        == (ROBOT_JOINTS.qd_max[rm.ARM] * lim.joint_speed_scale).tolist()
    )
    assert joints.qdd_max.tolist() == [
        lim.base_acceleration,
        lim.base_acceleration,
        lim.base_yaw_acceleration,
        *[lim.arm_acceleration] * 6,
    ]
    assert np.array_equal(joints.q_min, ROBOT_JOINTS.q_min)
    assert np.array_equal(joints.q_max, ROBOT_JOINTS.q_max)
    assert np.array_equal(joints.effort_max, ROBOT_JOINTS.effort_max)


@pytest.mark.parametrize(
    ("field", "value"),
    [("base_speed", 1.6), ("base_yaw_rate", 3.5), ("base_yaw_acceleration", 3.1)],
)
def test_a_profile_that_loosens_a_hardware_limit_is_refused(field, value):
    robot = robot_with(PROFILE, {"limits": {field: value}}, "test")
    with pytest.raises(ProfileError, match="may only tighten") as err:
        ROBOT_JOINTS.within(robot)
    assert err.value.field == f"limits.{field}"
