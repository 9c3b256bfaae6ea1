"""MJCF generators for the NerveNet agents (Centipede, CpCentipede, Snake, the Walkers).

The bodies, joints, ranges, gears, densities and names follow the original NerveNet release
(see ``shared/reference/original-nervenet.md``). Everything is generated from a few numbers, so
the committed files under ``assets/mjcf/`` can be checked against the generator.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from pathlib import Path

NUMBER_WORDS = {
    3: "Three", 4: "Four", 5: "Five", 6: "Six", 7: "Seven", 8: "Eight", 9: "Nine", 10: "Ten",
    12: "Twelve", 14: "Fourteen", 20: "Twenty", 30: "Thirty", 40: "Forty",
}
CENTIPEDE_LEGS = (4, 6, 8, 10, 12, 14, 20, 30, 40)
CP_CENTIPEDE_LEGS = (6, 8, 10, 12, 14)
SNAKE_PODS = (3, 4, 5, 6, 7, 8, 9, 10)
# Motors removed in the "crippled" centipede: the front torso's legs.
CRIPPLED_JOINTS = ("lefthip_0", "ankle_0", "righthip_1", "ankle_1")


def _leg(k: int, indent: str, limb: float = 1.0) -> list[str]:
    """One leg (thigh + foot) of a centipede torso: even k on the left, odd k on the right;
    ``limb`` scales the thigh's and the foot's length (the hip stays on the torso)."""
    side = -1.0 if k % 2 == 0 else 1.0
    hip = "lefthip" if k % 2 == 0 else "righthip"
    y_hip, y_thigh, y_foot = 0.28 * side, 0.28 * side * limb, 0.6 * side * limb
    axis = "1 0 0" if k % 2 == 0 else "-1 0 0"
    i2 = indent + "  "
    return [
        f'{indent}<body name="legbody_{k}" pos="0 {y_hip:g} 0">',
        f'{i2}<joint name="{hip}_{k}" type="hinge" pos="0 0 0" axis="0 0 1" range="-40 40"/>',
        f'{i2}<geom name="legGeom_{k}" type="capsule" fromto="0 0 0 0 {y_thigh:g} 0" size="0.08"/>',
        f'{i2}<body name="frontFoot_{k}" pos="0 {y_thigh:g} 0">',
        f'{i2}  <joint name="ankle_{k}" type="hinge" pos="0 0 0" axis="{axis}" range="30 100"/>',
        f'{i2}  <geom name="footGeom_{k}" type="capsule" fromto="0 0 0 0 {y_foot:g} 0"'
        ' size="0.08"/>',
        f"{i2}</body>",
        f"{indent}</body>",
    ]


def _torso(i: int, n_torsos: int, indent: str, limb: float = 1.0) -> list[str]:
    """Torso i with its two legs and, recursively, the torsos behind it."""
    i2 = indent + "  "
    if i == 0:
        lines = [
            f'{indent}<body name="torso_0" pos="0 0 0.75">',
            f'{i2}<joint name="root" type="free" pos="0 0 0" armature="0" damping="0"'
            ' limited="false"/>',
        ]
    else:
        lines = [
            f'{indent}<body name="torso_{i}" pos="0.5 0 0">',
            f'{i2}<joint name="body_{i}" type="hinge" pos="-0.25 0 0" axis="0 0 1"'
            ' range="-20 20"/>',
            f'{i2}<joint name="bodyupdown_{i}" type="hinge" pos="-0.25 0 0" axis="0 1 0"'
            ' range="-10 30"/>',
        ]
    lines.append(f'{i2}<geom name="torsoGeom_{i}" type="sphere" pos="0 0 0" size="0.25"'
                 ' density="100"/>')
    lines += _leg(2 * i, i2, limb) + _leg(2 * i + 1, i2, limb)
    if i + 1 < n_torsos:
        lines += _torso(i + 1, n_torsos, i2, limb)
    lines.append(f"{indent}</body>")
    return lines


def centipede_xml(num_legs: int, crippled: bool = False, limb: float = 1.0) -> str:
    """MJCF text of Centipede-``num_legs`` (CpCentipede when ``crippled``); ``limb`` scales the
    length of every leg's thigh and foot (their mass follows from the density)."""
    if num_legs < 4 or num_legs % 2:
        raise ValueError(f"a centipede needs an even number of legs >= 4, got {num_legs}")
    _check_limb(limb)
    n_torsos = num_legs // 2
    name = ("CpCentipede" if crippled else "Centipede") + NUMBER_WORDS.get(num_legs, str(num_legs))
    motors = []
    for i in range(n_torsos):
        for k in (2 * i, 2 * i + 1):
            hip = "lefthip" if k % 2 == 0 else "righthip"
            motors += [(f"{hip}_{k}", 150), (f"ankle_{k}", 150)]
    for i in range(1, n_torsos):
        motors += [(f"body_{i}", 100), (f"bodyupdown_{i}", 100)]
    if crippled:
        motors = [m for m in motors if m[0] not in CRIPPLED_JOINTS]
    lines = [
        f'<mujoco model="{name}">',
        '  <compiler angle="degree" coordinate="local" inertiafromgeom="true"/>',
        '  <option integrator="RK4" timestep="0.01"/>',
        "  <default>",
        '    <joint armature="1" damping="1" limited="true"/>',
        '    <geom conaffinity="0" condim="3" density="25" friction="1.5 0.1 0.1" margin="0.01"'
        ' rgba="0.8 0.6 0.4 1"/>',
        "  </default>",
        "  <asset>",
        '    <texture name="grid" type="2d" builtin="checker" rgb1="0.1 0.2 0.3"'
        ' rgb2="0.2 0.3 0.4" width="512" height="512"/>',
        '    <material name="grid" texture="grid" texrepeat="40 40" reflectance="0.2"/>',
        "  </asset>",
        "  <worldbody>",
        '    <light cutoff="100" diffuse="1 1 1" dir="0 0 -1.3" directional="true"'
        ' pos="0 0 1.3" specular=".1 .1 .1"/>',
        '    <geom name="floor" type="plane" pos="0 0 0" size="40 40 40" conaffinity="1"'
        ' condim="3" material="grid" rgba="0.8 0.9 0.8 1"/>',
    ]
    lines += _torso(0, n_torsos, "    ", limb)
    lines += ["  </worldbody>", "  <actuator>"]
    lines += [
        f'    <motor name="{j}" joint="{j}" ctrllimited="true" ctrlrange="-1 1" gear="{g}"/>'
        for j, g in motors
    ]
    lines += ["  </actuator>", "</mujoco>", ""]
    return "\n".join(lines)


def snake_xml(num_pods: int, limb: float = 1.0) -> str:
    """MJCF text of Snake-``num_pods`` (Gym's Swimmer extended to ``num_pods`` pods); ``limb``
    scales every pod's length."""
    if num_pods < 2:
        raise ValueError(f"a snake needs at least 2 pods, got {num_pods}")
    _check_limb(limb)
    name = "Snake" + NUMBER_WORDS.get(num_pods, str(num_pods))
    lines = [
        f'<mujoco model="{name}">',
        '  <compiler angle="degree" coordinate="local" inertiafromgeom="true"/>',
        '  <option density="4000" integrator="RK4" timestep="0.01" viscosity="0.1">',
        '    <flag contact="disable"/>',
        "  </option>",
        "  <default>",
        '    <geom conaffinity="0" condim="1" contype="0" rgba="0.8 0.6 0.4 1"/>',
        '    <joint armature="0.1"/>',
        "  </default>",
        "  <worldbody>",
        '    <light cutoff="100" diffuse="1 1 1" dir="0 0 -1.3" directional="true"'
        ' pos="0 0 1.3" specular=".1 .1 .1"/>',
        '    <geom name="floor" type="plane" pos="0 0 -0.1" size="40 40 0.1"'
        ' rgba="0.8 0.9 0.8 1"/>',
    ]
    indent = "    "
    for i in range(1, num_pods + 1):
        pos = "0 0 0" if i == 1 else f"{-limb:g} 0 0"
        lines.append(f'{indent}<body name="podBody_{i}" pos="{pos}">')
        i2 = indent + "  "
        lines.append(f'{i2}<geom name="podGeom_{i}" type="capsule" density="1000"'
                     f' fromto="0 0 0 {-limb:g} 0 0" size="0.1"/>')
        if i == 1:
            lines += [
                f'{i2}<joint name="slider1" type="slide" pos="0 0 0" axis="1 0 0"/>',
                f'{i2}<joint name="slider2" type="slide" pos="0 0 0" axis="0 1 0"/>',
                f'{i2}<joint name="rot_1" type="hinge" pos="0 0 0" axis="0 0 1"/>',
                f'{i2}<site name="tip" pos="0 0 0" size="0.02"/>',
            ]
        else:
            lines.append(f'{i2}<joint name="rot_{i}" type="hinge" pos="0 0 0" axis="0 0 1"'
                         ' limited="true" range="-100 100"/>')
        indent = i2
    for i in range(num_pods, 0, -1):
        lines.append("    " + "  " * (i - 1) + "</body>")
    lines += ["  </worldbody>", "  <actuator>"]
    lines += [
        f'    <motor name="rot_{i}" joint="rot_{i}" ctrllimited="true" ctrlrange="-1 1"'
        ' gear="150"/>'
        for i in range(2, num_pods + 1)
    ]
    lines += ["  </actuator>", "</mujoco>", ""]
    return "\n".join(lines)


def _check_limb(limb: float) -> None:
    if not 0.25 <= limb <= 4.0:
        raise ValueError(f"a limb-length scale must lie in [0.25, 4], got {limb}")


def _makers(limb: float) -> dict[str, Callable[[], str]]:
    """Every generated body's name and the function that writes it (legs or pods ``limb``
    times as long; the Walkers only at 1)."""
    makers: dict[str, Callable[[], str]] = {}
    for n in CENTIPEDE_LEGS:
        makers["Centipede" + NUMBER_WORDS[n]] = partial(centipede_xml, n, limb=limb)
    for n in CP_CENTIPEDE_LEGS:
        makers["CpCentipede" + NUMBER_WORDS[n]] = partial(centipede_xml, n, True, limb)
    for n in SNAKE_PODS:
        makers["Snake" + NUMBER_WORDS[n]] = partial(snake_xml, n, limb)
    for name in WALKER_NAMES:
        makers[name] = partial(walker_xml, name)
    return makers


def generated_names() -> list[str]:
    """The names of the generated bodies (Centipede, CpCentipede, Snake, the Walkers)."""
    return list(_makers(1.0))


def model_xml(name: str, limb: float = 1.0) -> str:
    """MJCF text of the generated body ``name``; ``limb`` scales its legs' lengths (Centipede,
    CpCentipede: thighs and feet) or its pods' (Snake). The Walkers take none: their alive
    bands are heights of the torso, which longer legs would move."""
    makers = _makers(limb)
    if name not in makers:
        raise ValueError(f"no generated body named {name!r}")
    if name in WALKER_NAMES and limb != 1.0:
        raise ValueError(f"{name}: limb length scales Centipede, CpCentipede and Snake "
                         "bodies only (a Walker's alive band is a torso height, which "
                         "longer legs move); perturb its mass, gear or friction instead")
    return makers[name]()


def all_models() -> dict[str, str]:
    """Every generated model, by name."""
    return {name: make() for name, make in _makers(1.0).items()}


def write_assets(directory: str | Path) -> list[Path]:
    """Write every model as ``<Name>.xml`` into ``directory``; returns the written paths."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, xml in all_models().items():
        path = out / f"{name}.xml"
        path.write_text(xml)
        paths.append(path)
    return paths


# -- the Walker task set (paper section 5.3) -------------------------------------------------
# The original release states these bodies in world coordinates (MuJoCo 3+ refuses that); they
# are described here the same way and written out in local ones (``_body_xml``). No body is
# rotated, so a local position is the world one minus the parent body's world position.
WALKER_NAMES = ("WalkerHopper", "WalkerHalfHumanoid", "WalkerOstrich", "WalkerWolf", "WalkerHorse",
                "WalkerKangaroo")
_WALKER_DEFAULTS = {  # the Hopper has defaults of its own; the other five share one set
    "hopper": ['<joint armature="1" damping="1" limited="true"/>',
               '<geom conaffinity="1" condim="1" contype="1" margin="0.001" rgba="0.8 0.6 0.4 1"'
               ' solimp=".8 .8 .01" solref=".02 1"/>'],
    "walker": ['<joint armature="0.01" damping=".1" limited="true"/>',
               '<geom conaffinity="0" condim="3" contype="1" density="1000" friction=".7 .1 .1"'
               ' rgba="0.8 0.6 0.4 1"/>'],
}


def _fmt(*xs: float) -> str:
    return " ".join(f"{x:.6g}" for x in xs)


def _sub(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, ...]:
    return tuple(round(x - y, 9) for x, y in zip(a, b, strict=True))


def _body_xml(body: dict, parent: tuple[float, float, float], indent: str) -> list[str]:
    """One body (world coordinates in ``body``) written in local coordinates."""
    at, i2 = body["pos"], indent + "  "
    lines = [f'{indent}<body name="{body["name"]}" pos="{_fmt(*_sub(at, parent))}">']
    for name, pos, extra in body.get("joints", ()):
        lines.append(f'{i2}<joint name="{name}" pos="{_fmt(*_sub(pos, at))}" {extra}/>')
    for name, a, b, extra in body.get("geoms", ()):
        fromto = _fmt(*_sub(a, at), *_sub(b, at))
        lines.append(f'{i2}<geom name="{name}" type="capsule" fromto="{fromto}" {extra}/>')
    for name, pos in body.get("sites", ()):
        lines.append(f'{i2}<site name="{name}" pos="{_fmt(*_sub(pos, at))}" size="0.08 0.08"/>')
    for child in body.get("children", ()):
        lines += _body_xml(child, at, i2)
    return lines + [f"{indent}</body>"]


def _walker_leg(i: int, x: float, y: float, foot_shift: float) -> dict:
    """Thigh, leg and foot of leg ``i`` hanging at (x, y): three hinges about -y."""
    hinge = 'axis="0 -1 0" type="hinge"'
    foot = {"name": f"foot_{i}", "pos": (x + foot_shift, y, 0.1),
            "joints": [(f"footjoint_{i}", (x, y, 0.1), f'{hinge} range="-45 45"')],
            "geoms": [(f"footgeom_{i}", (x - 0.13, y, 0.1), (x + 0.26, y, 0.1),
                       'size="0.06" friction="2.0"')]}
    leg = {"name": f"leg_{i}", "pos": (x, y, 0.35),
           "joints": [(f"legjoint_{i}", (x, y, 0.6), f'{hinge} range="-150 0"')],
           "geoms": [(f"leggeom_{i}", (x, y, 0.6), (x, y, 0.1), 'size="0.04" friction="0.9"')],
           "children": [foot]}
    return {"name": f"thigh_{i}", "pos": (x, y, 1.05),
            "joints": [(f"thighjoint_{i}", (x, y, 1.05), f'{hinge} range="-50 50"')],
            "geoms": [(f"thighgeom_{i}", (x, y, 1.05), (x, y, 0.6), 'size="0.05" friction="0.9"')],
            "children": [leg]}


def _appendage(body: str, joint: str, at: tuple, rng: str, geoms: list, sites=()) -> dict:
    """A tail or a head: one body on one hinge about -y at ``at``."""
    return {"name": body, "pos": at, "sites": list(sites),
            "joints": [(joint, at, f'axis="0 -1 0" type="hinge" range="{rng}"')], "geoms": geoms}


def _tailed(back: tuple, front: tuple, density: int, tail_end: tuple, rng: str,
            head: list, head_site: tuple, tail_gear: int, legs: list) -> dict:
    """A two-legged walker with a tail at the torso's back end and a head at its front: the
    Ostrich and the Kangaroo. ``head`` lists two (geom, far end, radius): the first starts at
    the neck joint, the second at the head site."""
    fr = 'friction="0.9"'
    return dict(
        geoms=[("torso_geom", back, front, f'size="0.05" {fr} density="{density}"')],
        parts=[_appendage("tail", "tailjoint", back, rng, [
                   ("tailgeom", back, tail_end, f'size="0.05" {fr} density="500"')]),
               _appendage("headbody", "neckjoint", front, rng, [
                   (name, head_start, end, f'size="{r:g}" {fr} density="200"')
                   for (name, end, r), head_start in zip(head, (front, head_site), strict=True)],
                   [("head", head_site)])],
        legs=[(0, 0), (0, 0)], foot=0.13,
        motors=legs + [("tailjoint", tail_gear), ("neckjoint", 100)])


def _walker_spec(name: str) -> dict:
    """Torso geoms and sites, appendages, legs (x, y), foot offset, motors (joint, gear)."""
    upright = [("torso_geom", (0, 0, 1.45), (0, 0, 1.05), 'size="0.05" friction="0.9"')]
    cheetah = 'size="0.046" density="500"'
    legs = lambda n: [(f"{j}joint_{i}", 100) for i in range(1, n + 1)  # noqa: E731
                      for j in ("thigh", "leg", "foot")]
    specs = {
        "WalkerHopper": dict(defaults="hopper", floor="20 20 .125", geoms=upright, legs=[(0, 0)],
                             foot=0.13, motors=[(j, 200) for j, _ in legs(1)]),
        "WalkerHalfHumanoid": dict(geoms=upright, legs=[(0, 0), (0, 0)], foot=0.13,
                                   motors=legs(2)),
        "WalkerOstrich": _tailed((-0.2, 0, 1.0), (0.1, 0, 1.1), 300, (-0.5, 0, 1.0), "-50 50",
                                 [("neck", (0.2, 0, 1.55), 0.05), ("head", (0.3, 0, 1.45), 0.05)],
                                 (0.2, 0, 1.55), tail_gear=100, legs=legs(2)),
        "WalkerKangaroo": _tailed((-0.3, 0, 1.0), (0.5, 0, 1.2), 400, (-0.6, 0, 0.2), "-50 10",
                                  [("ear", (0.4, 0, 1.3), 0.03), ("mouth", (0.65, 0, 1.2), 0.04)],
                                  (0.5, 0, 1.2), tail_gear=200, legs=legs(2)),
        "WalkerWolf": dict(  # the release's WalkersHalfcheetah: two legs and a neck
            geoms=[("torso", (-0.5, 0, 1.05), (0.5, 0, 1.05), cheetah)],
            sites=[("front", (-0.5, 0, 1.05)), ("back", (0.5, 0, 1.05))],
            parts=[_appendage("headbody", "neckjoint", (0.5, 0, 1.05), "-50 50", [
                ("neck", (0.5, 0, 1.05), (0.5, 0, 1.65), cheetah),
                ("head", (0.5, 0, 1.65), (0.8, 0, 1.46), cheetah)], [("tip", (0.5, 0, 1.65))])],
            legs=[(0.5, 0), (-0.5, 0)], foot=0.065, motors=legs(2) + [("neckjoint", 100)]),
        "WalkerHorse": dict(  # the release's WalkersFullcheetah: four legs
            geoms=[("torso", (-0.5, 0, 1.05), (0.5, 0, 1.05), cheetah),
                   ("neck", (0.5, 0, 1.05), (0.7, 0, 1.25), cheetah),
                   ("head", (0.7, 0, 1.25), (0.8, 0, 1.15), cheetah),
                   ("torsoFront", (0.5, -0.1, 1.05), (0.5, 0.1, 1.05), cheetah),
                   ("torsoBack", (-0.5, -0.1, 1.05), (-0.5, 0.1, 1.05), cheetah)],
            sites=[("front", (-0.5, 0, 1.05)), ("back", (0.5, 0, 1.05))],
            legs=[(0.5, 0.1), (0.5, -0.1), (-0.5, 0.1), (-0.5, -0.1)], foot=0.065,
            motors=legs(4)),
    }
    if name not in specs:
        raise ValueError(f"unknown walker {name!r}; choose one of {list(WALKER_NAMES)}")
    return specs[name]


def walker_xml(name: str) -> str:
    """MJCF text (local coordinates) of the Walker ``name`` (one of ``WALKER_NAMES``)."""
    spec = _walker_spec(name)
    root = (0.0, 0.0, 1.25)
    free = 'armature="0" damping="0" limited="false" stiffness="0"'
    torso = {"name": "torso", "pos": root, "geoms": spec["geoms"], "sites": spec.get("sites", []),
             "joints": [("rootx", (0, 0, 0), f'axis="1 0 0" type="slide" {free}'),
                        ("rootz", (0, 0, 0), f'axis="0 0 1" type="slide" ref="1.25" {free}'),
                        ("rooty", root, f'axis="0 1 0" type="hinge" {free}')],
             "children": spec.get("parts", []) + [
                 _walker_leg(i + 1, x, y, spec["foot"]) for i, (x, y) in enumerate(spec["legs"])]}
    lines = [f'<mujoco model="{name}">',
             '  <compiler angle="degree" coordinate="local" inertiafromgeom="true"/>',
             '  <option integrator="RK4" timestep="0.002"/>', "  <default>"]
    lines += ["    " + x for x in _WALKER_DEFAULTS[spec.get("defaults", "walker")]]
    lines += ["  </default>", "  <worldbody>",
              '    <light cutoff="100" diffuse="1 1 1" dir="0 0 -1.3" directional="true"'
              ' pos="0 0 1.3" specular=".1 .1 .1"/>',
              '    <geom name="floor" type="plane" pos="0 0 0"'
              f' size="{spec.get("floor", "40 40 40")}" conaffinity="1" condim="3"'
              ' rgba="0.8 0.9 0.8 1"/>']
    lines += _body_xml(torso, (0.0, 0.0, 0.0), "    ")
    lines += ["  </worldbody>", "  <actuator>"]
    lines += [f'    <motor name="{j}" joint="{j}" ctrllimited="true" ctrlrange="-1 1" gear="{g}"/>'
              for j, g in spec["motors"]]
    return "\n".join(lines + ["  </actuator>", "</mujoco>", ""])
