"""Generator of the arm model files shipped in ``drake_plant/plant/models/``.

Run ``python -m drake_plant.plant.arm_models`` to rewrite the URDF files; the
committed files are its output, so a reader can check every mass and inertia
against the primitive solid it comes from.

Two arms:

``ns12_like.urdf``
    A 6-axis industrial arm of the 12 kg payload, 1.85 m reach class of the
    paper's robot (COMAU NS 12-1.85: payload 12 kg, maximum reach 1.85 m,
    per the manufacturer's published headline figures). Link lengths are
    chosen to give that reach (shoulder offset 0.15 m, upper arm 0.79 m,
    elbow offset 0.15 m, forearm 0.86 m, wrist-flange 0.10 m: wrist-centre
    reach 0.15 + 0.79 + sqrt(0.15^2 + 0.86^2) = 1.81 m, TCP reach about
    2.0 m). Masses and inertias are our estimates from primitive solids
    (cast aluminium/steel links; moving mass about 160 kg, base 80 kg, close
    to the 200-300 kg robot mass typical of the class), not manufacturer
    data. Gear ratios, rotor inertias, torque constants, current limits and
    friction are typical of 1-3 kW AC servo drives with harmonic/cycloid
    reducers in this class; they are our estimates, documented per joint.
``vendor_arm_6dof.urdf``
    The NS12-class arm written as ROS-Industrial and manufacturers'
    description packages write theirs: ``base_link`` with a massless
    ``base_link_inertia``, links ``link_1`` .. ``link_6``, massless
    ``flange`` and ``tool0`` frames on fixed joints, mesh geometry (a unit
    cube OBJ of our own, ``meshes/unit_box.obj``, scaled per link), both
    styles of ``<transmission>`` block (ros_control with
    ``<hardwareInterface>`` and ``<actuator><mechanicalReduction>``, and the
    older one with ``<mechanicalReduction>`` in the transmission), no
    ``drake:`` tags and no drive data: the scenario
    (``scenarios/vendor_arm.toml``) gives drive constants and rotor
    inertias; the gear ratios come from ``mechanicalReduction``. Its
    kinematics and masses are ns12_like's, so the default program shape runs
    on it unchanged.
``test_arm_4dof.urdf``
    A 4-axis arm with another kinematics (yaw, two pitch axes and a tool
    pitch, no wrist roll), carrying no drive data: the scenario that uses it
    supplies drive constants and friction. It proves the testbed and the
    sensor work for n != 6 joints without tuning.

Drive data the URDF format has no tag for (torque constant K_I, current
limit, friction, acceleration limit) sit in ``<vcs:drive joint=... />``
elements at robot level, read by :mod:`drake_plant.plant.arm`; Drake ignores them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from drake_plant.scenario import MODELS_DIR

__all__ = ["Joint", "Link", "Solid", "ns12_like", "test_arm_4dof", "write_urdf",
           "write_vendor_urdf"]


@dataclass
class Solid:
    """A primitive solid: its shape, pose in the link frame and mass."""

    shape: str  # "box" (size x y z) or "cylinder" (radius, length, along axis)
    dims: tuple
    xyz: tuple
    mass_kg: float
    axis: str = "z"  # cylinder axis in the link frame
    color: str = "0.9 0.45 0.1 1"

    def inertia(self) -> tuple[float, float, float]:
        """Principal moments about the centre of mass, in kg m^2 (link axes)."""
        m = self.mass_kg
        if self.shape == "box":
            x, y, z = self.dims
            return (m * (y * y + z * z) / 12, m * (x * x + z * z) / 12, m * (x * x + y * y) / 12)
        r, h = self.dims
        ax = m * r * r / 2
        tr = m * (3 * r * r + h * h) / 12
        return {"x": (ax, tr, tr), "y": (tr, ax, tr), "z": (tr, tr, ax)}[self.axis]

    def geometry_xml(self) -> str:
        if self.shape == "box":
            return '<box size="{} {} {}"/>'.format(*self.dims)
        return '<cylinder radius="{}" length="{}"/>'.format(*self.dims)

    def rpy(self) -> str:
        if self.shape == "cylinder" and self.axis == "x":
            return f"0 {math.pi / 2:.6f} 0"
        if self.shape == "cylinder" and self.axis == "y":
            return f"{math.pi / 2:.6f} 0 0"
        return "0 0 0"


@dataclass
class Link:
    name: str
    solid: Solid
    comment: str = ""


@dataclass
class Joint:
    name: str
    parent: str
    child: str
    xyz: tuple
    axis: tuple
    lower_deg: float = 0.0
    upper_deg: float = 0.0
    velocity_deg_s: float = 0.0
    effort_nm: float = 0.0
    gear_ratio: float = 0.0
    rotor_inertia: float = 0.0
    drive: dict = field(default_factory=dict)
    fixed: bool = False
    comment: str = ""


def _link_xml(link: Link) -> str:
    s = link.solid
    ixx, iyy, izz = s.inertia()
    geom = s.geometry_xml()
    origin = '<origin xyz="{} {} {}" rpy="{}"/>'.format(*s.xyz, s.rpy())
    com = '<origin xyz="{} {} {}"/>'.format(*s.xyz)
    comment = f"  <!-- {link.comment} -->\n" if link.comment else ""
    return (
        f"{comment}"
        f'  <link name="{link.name}">\n'
        f"    <inertial>\n      {com}\n      <mass value=\"{s.mass_kg}\"/>\n"
        f'      <inertia ixx="{ixx:.6g}" ixy="0" ixz="0" iyy="{iyy:.6g}" iyz="0"'
        f' izz="{izz:.6g}"/>\n'
        f"    </inertial>\n"
        f"    <visual>\n      {origin}\n      <geometry>{geom}</geometry>\n"
        f'      <material name="{link.name}_color"><color rgba="{s.color}"/></material>\n'
        f"    </visual>\n"
        f"    <collision>\n      {origin}\n      <geometry>{geom}</geometry>\n    </collision>\n"
        f"  </link>\n"
    )


def _joint_xml(j: Joint) -> str:
    comment = f"  <!-- {j.comment} -->\n" if j.comment else ""
    if j.fixed:
        return (
            f"{comment}"
            f'  <joint name="{j.name}" type="fixed">\n'
            f'    <parent link="{j.parent}"/>\n    <child link="{j.child}"/>\n'
            '    <origin xyz="{} {} {}"/>\n'.format(*j.xyz)
            + "  </joint>\n"
        )
    lo, hi = math.radians(j.lower_deg), math.radians(j.upper_deg)
    vel = math.radians(j.velocity_deg_s)
    out = (
        f"{comment}"
        f'  <joint name="{j.name}" type="revolute">\n'
        f'    <parent link="{j.parent}"/>\n    <child link="{j.child}"/>\n'
        '    <origin xyz="{} {} {}"/>\n'.format(*j.xyz)
        + '    <axis xyz="{} {} {}"/>\n'.format(*j.axis)
        + f'    <limit lower="{lo:.6f}" upper="{hi:.6f}" velocity="{vel:.6f}"'
        f' effort="{j.effort_nm:g}"/>\n'
        '    <dynamics damping="0" friction="0"/>\n'
        "  </joint>\n"
    )
    if j.gear_ratio:
        out += (
            f'  <transmission name="{j.name}_transmission">\n'
            "    <type>transmission_interface/SimpleTransmission</type>\n"
            f'    <joint name="{j.name}">'
            "<hardwareInterface>EffortJointInterface</hardwareInterface></joint>\n"
            f'    <actuator name="{j.name}_motor">\n'
            f'      <drake:gear_ratio value="{j.gear_ratio:g}"/>\n'
            f'      <drake:rotor_inertia value="{j.rotor_inertia:g}"/>\n'
            "    </actuator>\n  </transmission>\n"
        )
    return out


def _drive_xml(j: Joint) -> str:
    if not j.drive:
        return ""
    attrs = " ".join(f'{k}="{v:g}"' for k, v in j.drive.items())
    return f'  <vcs:drive joint="{j.name}" {attrs}/>\n'


def write_urdf(path: Path, name: str, header: str, links: list[Link], joints: list[Joint]) -> None:
    """Write one URDF file from links and joints."""
    parts = [
        '<?xml version="1.0"?>\n',
        f"<!--\n{header}\n"
        "  Generated by drake_plant/plant/arm_models.py; edit that file, not this one.\n-->\n",
        f'<robot name="{name}" xmlns:drake="http://drake.mit.edu"'
        ' xmlns:vcs="https://example.org/vcs-testbed">\n',
    ]
    parts += [_link_xml(link) for link in links]
    parts += [_joint_xml(j) for j in joints]
    drives = "".join(_drive_xml(j) for j in joints)
    if drives:
        parts.append(
            "  <!-- Drive data per joint (read by drake_plant.plant.arm, ignored by Drake):\n"
            "       torque_constant: K_I of eq. (2), joint-side Nm per motor A (motor Kt x gear\n"
            "         ratio x reducer efficiency); current_limit in A (peak);\n"
            "       coulomb_nm, viscous_nm_s: joint friction at operating temperature;\n"
            "       max_accel_deg_s2: acceleration limit used by the trajectory planner. -->\n"
        )
        parts.append(drives)
    parts.append("</robot>\n")
    path.write_text("".join(parts))


def ns12_like() -> tuple[list[Link], list[Joint]]:
    """Links and joints of the 6-axis, 12 kg, 1.85 m arm (see module docstring)."""
    grey = "0.35 0.35 0.38 1"
    orange = "0.95 0.45 0.05 1"
    links = [
        Link("base", Solid("cylinder", (0.25, 0.45), (0, 0, 0.225), 80.0, color=grey),
             "base: steel cylinder, bolted to the floor"),
        Link("link1", Solid("box", (0.45, 0.40, 0.30), (0.05, 0, 0.15), 55.0, color=orange),
             "turret carrying axis-2 and axis-3 motors"),
        Link("link2", Solid("box", (0.18, 0.22, 0.95), (0, 0, 0.395), 40.0, color=orange),
             "upper arm, 0.79 m between axes 2 and 3"),
        Link("link3", Solid("box", (0.35, 0.22, 0.25), (0.05, 0, 0.10), 30.0, color=orange),
             "elbow housing with axis-4..6 motors"),
        Link("link4", Solid("cylinder", (0.08, 0.70), (0.40, 0, 0), 18.0, axis="x", color=orange),
             "forearm tube, axis 4 to wrist 0.86 m"),
        Link("link5", Solid("box", (0.14, 0.12, 0.12), (0.0, 0, 0), 5.0, color=orange),
             "wrist (axis 5)"),
        Link("link6", Solid("cylinder", (0.05, 0.03), (0.015, 0, 0), 1.0, axis="x", color=grey),
             "flange"),
        Link("gripper", Solid("box", (0.10, 0.16, 0.10), (0.05, 0, 0), 3.0, color=grey),
             "gripper body, 3 kg"),
        Link("payload", Solid("box", (0.20, 0.20, 0.20), (0.10, 0, 0), 12.0,
                              color="0.2 0.5 0.9 1"),
             "payload: 12 kg, rated payload of the class; TCP at its far face"),
    ]
    # Speeds: typical of the class (about 160-550 deg/s); accelerations: our estimate.
    spec = [
        # name parent child xyz axis lo hi vel  N   Jr    K_I  Imax  Fc   Fv  amax
        ("joint1", "base", "link1", (0, 0, 0.45), (0, 0, 1), -170, 170, 170,
         150, 1.0e-4, 40.0, 25.0, 30.0, 25.0, 300),
        ("joint2", "link1", "link2", (0.15, 0, 0.30), (0, 1, 0), -85, 155, 160,
         160, 1.5e-4, 60.0, 30.0, 35.0, 30.0, 300),
        ("joint3", "link2", "link3", (0, 0, 0.79), (0, 1, 0), -170, 80, 170,
         120, 1.0e-4, 30.0, 25.0, 20.0, 15.0, 350),
        ("joint4", "link3", "link4", (0.15, 0, 0.15), (1, 0, 0), -210, 210, 450,
         80, 3.0e-5, 8.0, 15.0, 4.0, 2.5, 900),
        ("joint5", "link4", "link5", (0.71, 0, 0), (0, 1, 0), -130, 130, 375,
         80, 3.0e-5, 8.0, 15.0, 4.0, 2.5, 900),
        ("joint6", "link5", "link6", (0.10, 0, 0), (1, 0, 0), -270, 270, 550,
         50, 2.0e-5, 4.0, 15.0, 1.5, 0.8, 1200),
    ]
    joints = []
    for (name, parent, child, xyz, axis, lo, hi, vel, n, jr, ki, imax, fc, fv, amax) in spec:
        joints.append(Joint(
            name, parent, child, xyz, axis, lo, hi, vel, effort_nm=round(1.2 * ki * imax),
            gear_ratio=n, rotor_inertia=jr,
            drive=dict(torque_constant=ki, current_limit=imax, coulomb_nm=fc,
                       viscous_nm_s=fv, max_accel_deg_s2=amax)))
    joints.append(Joint("gripper_mount", "link6", "gripper", (0.03, 0, 0), (1, 0, 0), fixed=True))
    joints.append(Joint("payload_mount", "gripper", "payload", (0.10, 0, 0), (1, 0, 0),
                        fixed=True))
    return links, joints


def test_arm_4dof() -> tuple[list[Link], list[Joint]]:
    """A 4-axis arm of another kinematics, without drive data."""
    grey = "0.35 0.35 0.38 1"
    green = "0.2 0.65 0.3 1"
    links = [
        Link("base", Solid("cylinder", (0.18, 0.40), (0, 0, 0.20), 50.0, color=grey)),
        Link("column", Solid("cylinder", (0.12, 0.30), (0, 0, 0.15), 25.0, color=green)),
        Link("arm_a", Solid("box", (0.70, 0.14, 0.14), (0.35, 0, 0), 15.0, color=green),
             "first arm, 0.70 m, horizontal at zero"),
        Link("arm_b", Solid("box", (0.60, 0.12, 0.12), (0.30, 0, 0), 9.0, color=green),
             "second arm, 0.60 m"),
        Link("tool", Solid("box", (0.10, 0.14, 0.30), (0.0, 0, -0.15), 6.0, color=grey),
             "hanging tool with 4 kg of payload, pitch axis at its top"),
    ]
    joints = [
        Joint("yaw", "base", "column", (0, 0, 0.40), (0, 0, 1), -170, 170, 150),
        Joint("shoulder", "column", "arm_a", (0, 0, 0.30), (0, 1, 0), -60, 80, 150),
        Joint("elbow", "arm_a", "arm_b", (0.70, 0, 0), (0, 1, 0), -150, 150, 180),
        Joint("tool_pitch", "arm_b", "tool", (0.60, 0, 0), (0, 1, 0), -150, 150, 300),
    ]
    for j, n, jr, eff in zip(joints, (100, 100, 80, 50), (6e-5, 6e-5, 3e-5, 1e-5),
                             (600, 600, 300, 100), strict=True):
        j.gear_ratio, j.rotor_inertia, j.effort_nm = n, jr, eff
    return links, joints


def _vendor_link_xml(name: str, solid: Solid | None) -> str:
    if solid is None:
        return f'  <link name="{name}"/>\n'
    ixx, iyy, izz = solid.inertia()
    if solid.shape == "box":
        scale = "{} {} {}".format(*solid.dims)
    else:      # a cylinder becomes the box around it, its length along the axis
        r, h = solid.dims
        scale = f"{h} {2 * r} {2 * r}" if solid.axis == "x" else (
            f"{2 * r} {h} {2 * r}" if solid.axis == "y" else f"{2 * r} {2 * r} {h}")
    geom = f'<mesh filename="meshes/unit_box.obj" scale="{scale}"/>'
    origin = '<origin xyz="{} {} {}" rpy="0 0 0"/>'.format(*solid.xyz)
    return (
        f'  <link name="{name}">\n'
        f'    <inertial>\n      <origin xyz="{solid.xyz[0]} {solid.xyz[1]} {solid.xyz[2]}"/>\n'
        f'      <mass value="{solid.mass_kg}"/>\n'
        f'      <inertia ixx="{ixx:.6g}" ixy="0" ixz="0" iyy="{iyy:.6g}" iyz="0"'
        f' izz="{izz:.6g}"/>\n'
        f"    </inertial>\n"
        f"    <visual>\n      {origin}\n      <geometry>{geom}</geometry>\n    </visual>\n"
        f"    <collision>\n      {origin}\n      <geometry>{geom}</geometry>\n    </collision>\n"
        f"  </link>\n")


def write_vendor_urdf(path: Path) -> None:
    """Write ``vendor_arm_6dof.urdf``: ns12_like in the style of vendors' files."""
    links, joints = ns12_like()
    rename = {"base": "base_link", "link1": "link_1", "link2": "link_2", "link3": "link_3",
              "link4": "link_4", "link5": "link_5", "link6": "link_6", "gripper": "gripper",
              "payload": "payload"}
    parts = ['<?xml version="1.0"?>\n',
             "<!--\n  The NS12-class arm (ns12_like.urdf) written as vendors write arm files:\n"
             "  massless frames on fixed joints, meshes, two styles of transmission, no drive\n"
             "  data (scenarios/vendor_arm.toml gives it). Generated by\n"
             "  drake_plant/plant/arm_models.py; edit that file, not this one.\n-->\n",
             '<robot name="vendor_arm_6dof">\n']
    by_name = {link.name: link for link in links}
    parts.append(_vendor_link_xml("base_link", by_name["base"].solid))
    parts.append(_vendor_link_xml("base_link_inertia", None))
    for old in ("link1", "link2", "link3", "link4", "link5", "link6", "gripper", "payload"):
        parts.append(_vendor_link_xml(rename[old], by_name[old].solid))
    parts.append(_vendor_link_xml("flange", None))
    parts.append(_vendor_link_xml("tool0", None))
    parts.append('  <joint name="base_link-base_link_inertia" type="fixed">\n'
                 '    <parent link="base_link"/>\n    <child link="base_link_inertia"/>\n'
                 '    <origin xyz="0 0 0" rpy="0 0 0"/>\n  </joint>\n')
    moving = [j for j in joints if not j.fixed]
    for i, j in enumerate(moving):
        lo, hi = math.radians(j.lower_deg), math.radians(j.upper_deg)
        parts.append(
            f'  <joint name="joint_{i + 1}" type="revolute">\n'
            f'    <parent link="{rename[j.parent]}"/>\n    <child link="{rename[j.child]}"/>\n'
            '    <origin xyz="{} {} {}" rpy="0 0 0"/>\n'.format(*j.xyz)
            + '    <axis xyz="{} {} {}"/>\n'.format(*j.axis)
            + f'    <limit lower="{lo:.6f}" upper="{hi:.6f}" velocity='
            f'"{math.radians(j.velocity_deg_s):.6f}" effort="{j.effort_nm:g}"/>\n'
            "  </joint>\n")
        if i % 2 == 0:      # ros_control style
            parts.append(
                f'  <transmission name="trans_joint_{i + 1}">\n'
                "    <type>transmission_interface/SimpleTransmission</type>\n"
                f'    <joint name="joint_{i + 1}">\n'
                "      <hardwareInterface>hardware_interface/EffortJointInterface"
                "</hardwareInterface>\n    </joint>\n"
                f'    <actuator name="joint_{i + 1}_motor">\n'
                f"      <mechanicalReduction>{j.gear_ratio:g}</mechanicalReduction>\n"
                "    </actuator>\n  </transmission>\n")
        else:               # the older style
            parts.append(
                f'  <transmission name="trans_joint_{i + 1}" type="SimpleTransmission">\n'
                f'    <joint name="joint_{i + 1}"/>\n'
                f'    <actuator name="joint_{i + 1}_motor"/>\n'
                f"    <mechanicalReduction>{j.gear_ratio:g}</mechanicalReduction>\n"
                "  </transmission>\n")
    parts.append('  <joint name="joint_6-flange" type="fixed">\n'
                 '    <parent link="link_6"/>\n    <child link="flange"/>\n'
                 '    <origin xyz="0 0 0" rpy="0 0 0"/>\n  </joint>\n')
    parts.append('  <joint name="flange-gripper" type="fixed">\n'
                 '    <parent link="flange"/>\n    <child link="gripper"/>\n'
                 '    <origin xyz="0.03 0 0" rpy="0 0 0"/>\n  </joint>\n')
    parts.append('  <joint name="gripper-tool0" type="fixed">\n'
                 '    <parent link="gripper"/>\n    <child link="tool0"/>\n'
                 '    <origin xyz="0.10 0 0" rpy="0 0 0"/>\n  </joint>\n')
    parts.append('  <joint name="tool0-payload" type="fixed">\n'
                 '    <parent link="tool0"/>\n    <child link="payload"/>\n'
                 '    <origin xyz="0 0 0" rpy="0 0 0"/>\n  </joint>\n')
    parts.append("</robot>\n")
    path.write_text("".join(parts))


def main() -> None:
    """Write both URDF files into ``drake_plant/plant/models``."""
    links, joints = ns12_like()
    write_urdf(MODELS_DIR / "ns12_like.urdf", "ns12_like",
               "  6-axis industrial arm, 12 kg payload, about 1.85 m reach (COMAU NS 12-1.85\n"
               "  class, the robot of Indri et al. 2017). Dimensions from the headline reach;\n"
               "  masses, inertias and drive data are our estimates (see arm_models.py).",
               links, joints)
    write_vendor_urdf(MODELS_DIR / "vendor_arm_6dof.urdf")
    links, joints = test_arm_4dof()
    write_urdf(MODELS_DIR / "test_arm_4dof.urdf", "test_arm_4dof",
               "  4-axis test arm (yaw, pitch, pitch, tool pitch) with no drive data:\n"
               "  the scenario supplies K_I, current limits and friction.", links, joints)


if __name__ == "__main__":
    main()
