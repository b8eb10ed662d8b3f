"""Build the MuJoCo CubeSat from ``models/cubesat.xml`` and a configuration.

The XML is the reference layout (3U bus, four wheels in a pyramid, star-tracker camera, IMU
site). :func:`build_model` edits it through ``mujoco.MjSpec`` before compiling: wheel layout
(pyramid of four or three orthogonal), wheel inertia, limits and friction, bus mass, inertia
and centre of mass, time step. It also reads back what the rest of the code needs in plain
arrays (frames per ``docs/conventions.md``): the wheel spin axes in ``b``, the composite inertia
about the system centre of mass, and the star-tracker and IMU mounts.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from citlalli.errors import (
    ConfigError,
    check_choice,
    check_finite_fields,
    check_range,
    check_vector,
)
from citlalli.models import model_path
from citlalli.rotations import matrix_to_quat
from citlalli.sim.wheels import WheelConfig

WHEEL_LAYOUTS = ("pyramid4", "orthogonal3")

#: MuJoCo cameras look along their -Z with +Y up; the OpenCV camera frame ``c`` looks along +Z
#: with +Y down the image. ``v_c = R_CAM_MJ_TO_C @ v_mj``: a half turn about X.
R_CAM_MJ_TO_C = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class CubeSatConfig:
    """What a scenario may change about the spacecraft.

    ``inertia_kg_m2`` is ``(Ixx, Iyy, Izz, Ixy, Ixz, Iyz)`` of the bus structure (without the
    wheel rotors) about its centre of mass, in ``b`` axes. ``com_offset_m`` places that centre
    of mass relative to the geometric centre (``None``: as the mass layout puts it).
    """

    model_file: str | None = None
    wheel_layout: str = "pyramid4"
    wheel: WheelConfig = field(default_factory=WheelConfig)
    mass_kg: float | None = None
    inertia_kg_m2: tuple[float, ...] | None = None
    com_offset_m: tuple[float, float, float] | None = None
    timestep_s: float = 0.005
    bus_size_m: tuple[float, float, float] = (0.1, 0.1, 0.34)

    def __post_init__(self) -> None:
        check_finite_fields(self, "spacecraft")
        check_choice("spacecraft.wheel_layout", self.wheel_layout, WHEEL_LAYOUTS)
        check_range("spacecraft.timestep_s", self.timestep_s, 1e-5, 0.1)
        if self.mass_kg is not None:
            check_range("spacecraft.mass_kg", self.mass_kg, 0.0, 1000.0, lo_open=True)
        if self.com_offset_m is not None:
            check_vector("spacecraft.com_offset_m", self.com_offset_m, 3)
        check_vector("spacecraft.bus_size_m", self.bus_size_m, 3)
        for k, s in enumerate(self.bus_size_m):
            check_range(f"spacecraft.bus_size_m[{k}]", s, 0.0, 10.0, lo_open=True)
        if self.inertia_kg_m2 is not None:
            v = check_vector("spacecraft.inertia_kg_m2", self.inertia_kg_m2, 6)
            for k, name in enumerate(("Ixx", "Iyy", "Izz")):
                if v[k] <= 0:
                    raise ConfigError(f"spacecraft.inertia_kg_m2[{k}] ({name})", v[k], "> 0")
            full = _full_inertia(v)
            eig = np.linalg.eigvalsh(full)
            if eig[0] <= 0 or eig[2] > eig[0] + eig[1] + 1e-12:
                raise ConfigError(
                    "spacecraft.inertia_kg_m2",
                    self.inertia_kg_m2,
                    "a positive-definite inertia whose principal moments obey the triangle "
                    "inequality (I1 + I2 >= I3)",
                )


def _full_inertia(v: tuple[float, ...]) -> np.ndarray:
    ixx, iyy, izz, ixy, ixz, iyz = v
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def inertia_six(inertia: np.ndarray) -> tuple[float, float, float, float, float, float]:
    """A 3 x 3 inertia matrix (kg m^2) as MuJoCo's ``fullinertia`` and
    ``CubeSatConfig.inertia_kg_m2`` order it: ``(ixx, iyy, izz, ixy, ixz, iyz)``."""
    return (
        inertia[0, 0],
        inertia[1, 1],
        inertia[2, 2],
        inertia[0, 1],
        inertia[0, 2],
        inertia[1, 2],
    )


@dataclass(frozen=True)
class Mount:
    """A sensor's mount on the bus: ``R_bs`` (sensor axes to body) and position in ``b`` (m)."""

    R_bs: np.ndarray
    p_b: np.ndarray

    @property
    def q_bs(self) -> np.ndarray:
        return matrix_to_quat(self.R_bs)


@dataclass
class CubeSatModel:
    """A compiled CubeSat and the arrays derived from it."""

    model: mujoco.MjModel
    config: CubeSatConfig
    bus_id: int
    wheel_names: list[str]
    wheel_axes_b: np.ndarray  # (3, n): spin axes of the wheels, unit vectors in b
    wheel_mounts: list  # Mount (R_b_wheel, position in b) of each rotor at zero angle
    inertia_b: np.ndarray  # composite inertia of bus + rotors about the system CoM, b axes
    com_b: np.ndarray  # system centre of mass in b, m
    mass_kg: float
    star_tracker: Mount  # R_bc: camera frame c (OpenCV) to b
    star_tracker_fovy_deg: float
    star_tracker_resolution: tuple[int, int]
    imu: Mount  # R_bg


def body_inertia(model: mujoco.MjModel, body_id: int) -> np.ndarray:
    """A body's full inertia about its centre of mass, in the body's own axes (kg m^2)."""
    from citlalli.rotations import quat_to_matrix

    R = quat_to_matrix(model.body_iquat[body_id])
    return R @ np.diag(model.body_inertia[body_id]) @ R.T


def camera_mount(model: mujoco.MjModel, data: mujoco.MjData, name: str, bus_id: int) -> Mount:
    """Mount of a MuJoCo ``<camera>`` as ``R_bc`` of its OpenCV frame ``c`` (the one place
    where MuJoCo's camera convention is converted)."""
    cam = model.camera(name).id
    r_ib = data.xmat[bus_id].reshape(3, 3)
    r_i_cammj = data.cam_xmat[cam].reshape(3, 3)
    r_b_cammj = r_ib.T @ r_i_cammj
    p_b = r_ib.T @ (data.cam_xpos[cam] - data.xpos[bus_id])
    return Mount(R_bs=r_b_cammj @ R_CAM_MJ_TO_C, p_b=p_b)


def build_model(config: CubeSatConfig | None = None) -> CubeSatModel:
    """Compile the CubeSat for a configuration (see module docstring)."""
    config = config or CubeSatConfig()
    path = Path(config.model_file) if config.model_file else model_path("cubesat.xml")
    if not path.is_file():
        raise ConfigError("spacecraft.model_file", str(path), "an existing MuJoCo XML file")
    try:
        spec = mujoco.MjSpec.from_file(str(path))
    except Exception as exc:
        raise ConfigError(
            "spacecraft.model_file", str(path), f"a valid MuJoCo model ({exc})"
        ) from None
    spec.option.timestep = config.timestep_s
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_RK4

    wheel_names = sorted(b.name for b in spec.bodies if b.name.startswith("wheel_"))
    if config.wheel_layout == "orthogonal3":
        for name in wheel_names[3:]:
            spec.delete(spec.actuator(name))
            spec.delete(spec.body(name))
        wheel_names = wheel_names[:3]
        for name, axis in zip(wheel_names, np.eye(3), strict=True):
            spec.body(name).alt.zaxis = axis
    w = config.wheel
    for name in wheel_names:
        body = spec.body(name)
        body.mass = w.rotor_mass_kg
        body.inertia = [0.55 * w.inertia_kg_m2, 0.55 * w.inertia_kg_m2, w.inertia_kg_m2]
        joint = spec.joint(name)
        # MuJoCo 4 joint damping is a polynomial in the joint speed: keep only the linear term.
        damping = np.zeros_like(np.asarray(joint.damping, dtype=float))
        damping[0] = w.viscous_n_m_s_per_rad
        joint.damping = damping
        joint.frictionloss = 0.0  # Coulomb: citlalli.sim.wheels (a seized bearing sets it)
        act = spec.actuator(name)
        act.ctrlrange = [-w.max_torque_n_m, w.max_torque_n_m]

    bus = spec.body("bus")
    if (
        config.mass_kg is not None
        or config.inertia_kg_m2 is not None
        or config.com_offset_m is not None
    ):
        layout = spec.compile()
        bid = layout.body("bus").id
        d = mujoco.MjData(layout)
        mujoco.mj_forward(layout, d)
        r_i = d.ximat[bid].reshape(3, 3)
        inertia = r_i @ np.diag(layout.body_inertia[bid]) @ r_i.T
        bus.explicitinertial = True
        bus.mass = config.mass_kg if config.mass_kg is not None else float(layout.body_mass[bid])
        bus.ipos = config.com_offset_m if config.com_offset_m is not None else layout.body_ipos[bid]
        if config.inertia_kg_m2 is not None:
            inertia = _full_inertia(config.inertia_kg_m2)
        bus.fullinertia = list(inertia_six(inertia))
    model = spec.compile()
    return _describe(model, config, wheel_names)


def _describe(model: mujoco.MjModel, config: CubeSatConfig, wheel_names: list[str]) -> CubeSatModel:
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    bus_id = model.body("bus").id
    # qpos0 puts the bus at the identity attitude at the origin, so world coordinates are b.
    axes = np.stack([data.xmat[model.body(n).id].reshape(3, 3)[:, 2] for n in wheel_names], axis=1)
    wheel_mounts = [
        Mount(
            R_bs=data.xmat[model.body(n).id].reshape(3, 3).copy(),
            p_b=data.xpos[model.body(n).id].copy(),
        )
        for n in wheel_names
    ]
    bodies = [bus_id] + [model.body(n).id for n in wheel_names]
    masses = model.body_mass[bodies]
    com = (masses[:, None] * data.xipos[bodies]).sum(axis=0) / masses.sum()
    inertia = np.zeros((3, 3))
    for b, m in zip(bodies, masses, strict=True):
        r = data.ximat[b].reshape(3, 3)
        dvec = data.xipos[b] - com
        inertia += r @ np.diag(model.body_inertia[b]) @ r.T + m * (
            dvec @ dvec * np.eye(3) - np.outer(dvec, dvec)
        )
    cam = model.camera("star_tracker").id
    site = model.site("imu").id
    imu = Mount(R_bs=data.site_xmat[site].reshape(3, 3).copy(), p_b=data.site_xpos[site].copy())
    res = model.cam_resolution[cam]
    return CubeSatModel(
        model=model,
        config=config,
        bus_id=bus_id,
        wheel_names=wheel_names,
        wheel_axes_b=axes,
        wheel_mounts=wheel_mounts,
        inertia_b=inertia,
        com_b=com,
        mass_kg=float(masses.sum()),
        star_tracker=camera_mount(model, data, "star_tracker", bus_id),
        star_tracker_fovy_deg=float(model.cam_fovy[cam]),
        star_tracker_resolution=(int(res[0]), int(res[1])),
        imu=imu,
    )
