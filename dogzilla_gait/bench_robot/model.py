"""The bench robot's MuJoCo model: the envs' robot XML rebuilt for one :class:`BenchSpec`.

Read from the packaged ``dogzilla.xml`` and ``scene.xml`` (the floor), then changed as
text, so nothing of the env's model code is shared:

- every leg joint becomes two hinges in series on the same axis: the *motor* joint (the
  gearbox's input side, reflected: rotor inertia as armature, viscous damping, the dry
  friction set each step by the servo loop, the joint's range) and the *gap* joint (the
  output, free within ``±backlash/2`` and stopped at the ends by a stiff limit), so a
  reversal of the motor leaves the output still until the gap is crossed. The output
  angle is their sum;
- the position actuators are gone: the servo loop applies its torque to the motor joints
  itself (``qfrc_applied``), every 1 ms physics step;
- the geometry is the spec's hidden one (shoulder spacing, l1, l2, l3), the foot radius,
  masses, inertias and base COM the spec's, and the feet carry the spec's friction and
  contact softness (solref, solimp; the feet's contact priority makes theirs the ones
  used);
- sensors, keyframe and actuators are dropped; ``lifted`` welds the base in the air.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from typing import Dict, List, Tuple

import mujoco
import numpy as np

from dogzilla_gait.bench_robot.firmware import ENDS, SIDES
from dogzilla_gait.bench_robot.spec import CONTROL_PERIOD_S, NOMINAL_BASE_MASS_KG, BenchSpec
from dogzilla_gait.policies.gait_file import MODEL_XML
from dogzilla_gait.policies.kinematics import JOINT_NAMES, LEG_NAMES

SCENE_XML = MODEL_XML.parent / "scene.xml"
LIFTED_HEIGHT_M = 0.30  # the base on a stand: feet well clear of the floor
GAP_ARMATURE_KGM2 = 1e-7  # the output side's own gears: small against the links
GAP_LIMIT_TIMECONST_S = 2 * CONTROL_PERIOD_S  # the gear teeth's stop: as stiff as is stable
GAP_LIMIT_SOLIMP = "0.99 0.99 0.001"
MIN_GAP_RAD = 1e-5  # a spec's zero backlash: a gap below any reading's resolution
ROTOR_BODY_MASS_KG = 1e-5  # the motor joint's body: massless in effect


def joint_name(leg: str, joint: str) -> str:
    """The output (gap) joint of a servo, named as the env names its one joint."""
    return f"{leg}_{joint}_joint"


def motor_joint_name(leg: str, joint: str) -> str:
    """The motor (gearbox input) joint of a servo."""
    return f"{leg}_{joint}_motor"


def foot_site_name(leg: str) -> str:
    """The foot site (centre of the foot sphere)."""
    return f"{leg}_foot"


def foot_geom_name(leg: str) -> str:
    """The foot collision sphere."""
    return f"{leg}_foot_collision"


def _fmt(values: Tuple[float, ...]) -> str:
    return " ".join(f"{v:.9g}" for v in values)


def _scale_inertial(inertial: ET.Element, mass_scale: float, inertia_scale: float) -> None:
    inertial.set("mass", f"{float(inertial.get('mass', '0')) * mass_scale:.9g}")
    for key in ("fullinertia", "diaginertia"):
        if key in inertial.attrib:
            values = [float(v) * mass_scale * inertia_scale for v in inertial.get(key, "").split()]
            inertial.set(key, _fmt(tuple(values)))


def _split_joint(body: ET.Element, joint: ET.Element, spec: BenchSpec, index: int) -> None:
    """Turn ``body``'s hinge into a motor hinge and a gap hinge in series (see above)."""
    name = joint.get("name", "")
    leg, kind = name.split("_")[0], name.split("_")[1]
    out = ET.Element("body", {"name": f"{body.get('name')}_output"})
    for child in list(body):
        if child is not joint:
            body.remove(child)
            out.append(child)
    gap = max(spec.backlash_rad[index] / 2, MIN_GAP_RAD)
    attrs = {k: v for k, v in joint.attrib.items() if k in ("class", "axis")}
    joint.attrib.clear()
    joint.attrib.update(attrs)
    joint.set("name", motor_joint_name(leg, kind))
    joint.set("armature", f"{spec.rotor_inertia_kgm2[index]:.9g}")
    joint.set("damping", f"{spec.viscous_nms[index]:.9g}")
    joint.set("frictionloss", f"{spec.coulomb_nm[index] + spec.stribeck_nm[index]:.9g}")
    joint.set("solreffriction", f"{GAP_LIMIT_TIMECONST_S:g} 1")  # stiction, little creep
    joint.set("solimpfriction", GAP_LIMIT_SOLIMP)
    inertial = ET.Element(
        "inertial",
        {"pos": "0 0 0", "mass": f"{ROTOR_BODY_MASS_KG:g}", "diaginertia": "1e-10 1e-10 1e-10"},
    )
    body.insert(0, inertial)
    gap_joint = ET.Element("joint", dict(attrs))
    gap_joint.attrib.update(
        {
            "name": joint_name(leg, kind),
            "range": f"{-gap:.9g} {gap:.9g}",
            "armature": f"{GAP_ARMATURE_KGM2:g}",
            "damping": "0",
            "frictionloss": "0",
            "solreflimit": f"{GAP_LIMIT_TIMECONST_S:g} 1",
            "solimplimit": GAP_LIMIT_SOLIMP,
        }
    )
    out.insert(0, gap_joint)
    body.append(out)


def _place_leg(shoulder: ET.Element, leg_index: int, spec: BenchSpec) -> None:
    """Move a leg's bodies, foot and visuals to the hidden geometry; scale its masses."""
    side, end = SIDES[leg_index], ENDS[leg_index]
    shoulder.set("pos", _fmt((end * spec.body_length_m / 2, side * spec.body_width_m / 2, 0.0)))
    thigh = shoulder.find("body")
    assert thigh is not None
    calf = thigh.find("body")
    assert calf is not None
    thigh.set("pos", _fmt((0.0, side * spec.l1_m, 0.0)))
    calf.set("pos", _fmt((0.0, 0.0, -spec.l2_m)))
    for part in (shoulder, thigh, calf):
        inertial = part.find("inertial")
        assert inertial is not None
        _scale_inertial(inertial, spec.leg_mass_scale, spec.inertia_scale)
    for geom in thigh.findall("geom"):
        if geom.get("fromto"):
            geom.set("fromto", _fmt((0.0, 0.0, 0.0, 0.0, 0.0, -spec.l2_m)))
    foot = _fmt((0.0, 0.0, -spec.l3_m))
    for element in calf:
        if element.tag == "geom" and element.get("fromto"):
            element.set("fromto", _fmt((0.0, 0.0, 0.0, 0.0, 0.0, -spec.l3_m)))
        elif element.tag in ("geom", "site") and element.get("pos"):
            element.set("pos", foot)
            if element.tag == "geom":
                element.set("size", f"{spec.foot_radius_m:.9g}")
    collision = calf.find(f"geom[@name='{foot_geom_name(LEG_NAMES[leg_index])}']")
    assert collision is not None
    collision.set("friction", f"{spec.foot_friction:.9g} 0.005 0.0001")
    collision.set("solref", f"{spec.contact_timeconst_s:.9g} {spec.contact_dampratio:.9g}")
    collision.set("solimp", _fmt((spec.contact_dmin, spec.contact_dmax, spec.contact_width_m)))


def robot_xml(spec: BenchSpec, lifted: bool = False) -> str:
    """The robot's MJCF (the packaged one, rebuilt for ``spec``)."""
    root = ET.fromstring(MODEL_XML.read_text(encoding="utf-8"))
    option = root.find("option")
    assert option is not None
    option.set("timestep", f"{CONTROL_PERIOD_S:g}")
    for tag in ("actuator", "sensor", "keyframe"):
        for element in root.findall(tag):
            root.remove(element)
    base = root.find("worldbody/body[@name='base']")
    assert base is not None
    mass_scale = spec.base_mass_kg / NOMINAL_BASE_MASS_KG
    for inertial in (base.find("inertial"), base.find("body[@name='payload']/inertial")):
        assert inertial is not None
        _scale_inertial(inertial, mass_scale, spec.inertia_scale)
    base_inertial = base.find("inertial")
    assert base_inertial is not None
    com = np.array([float(v) for v in base_inertial.get("pos", "0 0 0").split()])
    com += (spec.com_offset_x_m, spec.com_offset_y_m, spec.com_offset_z_m)
    base_inertial.set("pos", _fmt(tuple(com)))
    if lifted:
        free = base.find("freejoint")
        assert free is not None
        base.remove(free)
        base.set("pos", _fmt((0.0, 0.0, LIFTED_HEIGHT_M)))
    for leg_index, leg in enumerate(LEG_NAMES):
        shoulder = base.find(f"body[@name='{leg}_shoulder']")
        assert shoulder is not None
        _place_leg(shoulder, leg_index, spec)
    _split_all_joints(base, spec)
    return ET.tostring(root, encoding="unicode")


def _split_all_joints(base: ET.Element, spec: BenchSpec) -> None:
    bodies: Dict[str, ET.Element] = {b.get("name", ""): b for b in base.iter("body")}
    for leg_index, leg in enumerate(LEG_NAMES):
        for joint_index, kind in enumerate(JOINT_NAMES):
            body = bodies[f"{leg}_{kind}"]
            joint = body.find("joint")
            assert joint is not None
            _split_joint(body, joint, spec, 3 * leg_index + joint_index)


def build_model(spec: BenchSpec, lifted: bool = False) -> mujoco.MjModel:
    """The bench robot on the packaged floor (``scene.xml`` with this robot included)."""
    scene = SCENE_XML.read_text(encoding="utf-8")
    assets = {"dogzilla.xml": robot_xml(spec, lifted).encode("utf-8")}
    return mujoco.MjModel.from_xml_string(scene, assets)


def servo_addresses(model: mujoco.MjModel) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """qpos and dof addresses of the 12 motor joints and the 12 gap joints (actuator order)."""
    found: List[Tuple[int, int, int, int]] = []
    for leg in LEG_NAMES:
        for kind in JOINT_NAMES:
            motor = model.joint(motor_joint_name(leg, kind))
            gap = model.joint(joint_name(leg, kind))
            found.append(
                (
                    int(motor.qposadr[0]),
                    int(motor.dofadr[0]),
                    int(gap.qposadr[0]),
                    int(gap.dofadr[0]),
                )
            )
    columns = np.array(found).T
    return columns[0], columns[1], columns[2], columns[3]
