"""Contact extraction on a tiny inline model: a hinge arm pushing a free block."""

from __future__ import annotations

import mujoco
import numpy as np

from robot_emulator.contact import ContactForces

# A 0.5 m link on a vertical hinge at the origin (the "robot") and a 1 kg block on the
# floor at +y: turning the hinge positive (counter-clockwise) sweeps the link's tip
# from +x toward +y into the block.
XML = """
<mujoco>
  <option timestep="0.001" jacobian="dense" cone="elliptic"/>
  <worldbody>
    <geom name="floor" type="plane" size="2 2 0.1" contype="1" conaffinity="3"/>
    <body name="arm" pos="0 0 0.1">
      <joint name="hinge" type="hinge" axis="0 0 1" damping="1"/>
      <geom name="link" type="capsule" fromto="0 0 0 0.5 0 0" size="0.03" mass="1"
            contype="2" conaffinity="1"/>
    </body>
    <body name="block" pos="0.4 0.2 0.1">
      <freejoint/>
      <geom name="block" type="box" size="0.05 0.05 0.1" mass="1" contype="1" conaffinity="3"/>
    </body>
  </worldbody>
  <actuator><motor joint="hinge"/></actuator>
</mujoco>
"""


def _setup() -> tuple[mujoco.MjModel, mujoco.MjData, ContactForces]:
    m = mujoco.MjModel.from_xml_string(XML)
    d = mujoco.MjData(m)
    robot = np.array([m.geom(i).name == "link" for i in range(m.ngeom)])
    floor = np.array([m.geom(i).name == "floor" for i in range(m.ngeom)])
    return m, d, ContactForces(m, robot, floor)


def test_env_force_opposes_the_push_and_floor_is_ignored() -> None:
    m, d, cf = _setup()
    mujoco.mj_forward(m, d)
    assert cf.update(d) == 0.0  # only block-floor contacts so far
    d.ctrl[0] = 3.0  # push counter-clockwise into the block
    peak = 0.0
    for _ in range(600):
        mujoco.mj_step(m, d)
        f = cf.update(d)
        if f > peak:
            peak = f
            # environment pushes the hinge back: negative generalized force
            assert cf.qfrc_env[0] < 0
            # robot pushes the block toward +y (counter-clockwise tangent at the tip ~ +y)
            assert cf.force_on_env_N[1] > 0
    assert peak > 1.0


def test_generalized_force_matches_contact_wrench() -> None:
    m, d, cf = _setup()
    d.ctrl[0] = 3.0
    for _ in range(300):
        mujoco.mj_step(m, d)
    # recompute the forces at a consistent instant
    mujoco.mj_forward(m, d)
    f = cf.update(d)
    assert f > 0
    # τ = (p × F)_z summed over robot contacts, with F the force on the robot
    tau = 0.0
    f6 = np.zeros(6)
    for i in range(d.ncon):
        if {m.geom(d.contact.geom1[i]).name, m.geom(d.contact.geom2[i]).name} != {"link", "block"}:
            continue
        mujoco.mj_contactForce(m, d, i, f6)
        f_on_g2 = f6[:3] @ d.contact.frame[i].reshape(3, 3)
        f_robot = -f_on_g2 if m.geom(d.contact.geom2[i]).name == "block" else f_on_g2
        r = d.contact.pos[i] - d.xpos[1]
        tau += r[0] * f_robot[1] - r[1] * f_robot[0]
    np.testing.assert_allclose(cf.qfrc_env[0], tau, rtol=1e-6, atol=1e-9)


def test_pyramidal_cone_reads_forces_through_mj_contact_force() -> None:
    # elliptic cones take the efc_force rows directly; pyramidal ones must be decoded
    m = mujoco.MjModel.from_xml_string(XML.replace('cone="elliptic"', 'cone="pyramidal"'))
    d = mujoco.MjData(m)
    robot = np.array([m.geom(i).name == "link" for i in range(m.ngeom)])
    floor = np.array([m.geom(i).name == "floor" for i in range(m.ngeom)])
    cf = ContactForces(m, robot, floor)
    d.ctrl[0] = 3.0
    for _ in range(300):
        mujoco.mj_step(m, d)
    mujoco.mj_forward(m, d)
    assert cf.update(d) > 0
    expected = np.zeros(3)
    f6 = np.zeros(6)
    for i in range(d.ncon):
        if {m.geom(d.contact.geom1[i]).name, m.geom(d.contact.geom2[i]).name} != {"link", "block"}:
            continue
        mujoco.mj_contactForce(m, d, i, f6)
        f_on_g2 = f6[:3] @ d.contact.frame[i].reshape(3, 3)
        expected += f_on_g2 if m.geom(d.contact.geom1[i]).name == "link" else -f_on_g2
    np.testing.assert_allclose(cf.force_on_env_N, expected, rtol=1e-12, atol=1e-12)
    # a later update without robot contact clears the sums
    d.ctrl[0] = 0.0
    d.qpos[0] = -1.0
    mujoco.mj_forward(m, d)
    assert cf.update(d) == 0.0
    assert cf.n_contacts == 0
    np.testing.assert_array_equal(cf.qfrc_env, 0.0)
    np.testing.assert_array_equal(cf.force_on_env_N, 0.0)
