"""The shared config schema: the sections both the ground station and the emulator read.

One TOML file describes a whole mission, so the offline simulator, the live GCS and the vehicle
emulator can all be pointed at the same file and agree.  The sections both sides need (region,
camera, tree, targets, sensor, mission, simulation, origin) are defined here, in the shared core;
each program adds its own sections beside its code (``gcs.config``: tracker, planner, ``[gcs]``;
``sim_vehicles.config``: ``[emulator]``) by extending :class:`SharedConfig`, and reads the file
with :func:`load_sections`, which leaves the other program's sections to it (see
:data:`FILE_SECTIONS`).

Every model forbids unknown keys and is strict about types, so a typo or a string where a number
belongs is refused *before* anything runs; :func:`describe_errors` turns pydantic's report into
one line per problem naming the field, the value and the reason.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any, Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from vehicles.core.quadtree import MAX_DEPTH, QuadTree
from vehicles.core.sensor import SensorModel
from vehicles.core.targets import TargetModel

CONFIG_DIR = Path(__file__).resolve().parents[2] / "config"
# The live default ships inside the package (package data beside this module), so both live commands find
# it from any directory and in any install; config/demo.toml is a link to it.
LIVE_DEFAULT_CONFIG = Path(__file__).resolve().parent / "live.toml"

# Every top-level table a mission file may hold.  A program reading the file validates its own sections
# strictly and passes over the other program's (the GCS does not check [emulator], the emulator does not
# check [gcs]); any other top-level key is still refused as unknown.  tests/unit/test_import_rule.py checks this
# list against the two programs' root models.
FILE_SECTIONS = frozenset(
    {
        "region",
        "camera",
        "tree",
        "targets",
        "sensor",
        "mission",
        "simulation",
        "origin",  # shared (here)
        "tracker",
        "planner",
        "gcs",
        "vehicle_model",  # the ground station's (gcs.config)
        "emulator",  # the emulator's (sim_vehicles.config)
    }
)


class ConfigError(ValueError):
    """A configuration that must be refused; ``str()`` is the one-line message for the user."""


class ConfigSection(BaseModel):
    """Every section: unknown keys refused, types strict (TOML values are not coerced), values frozen."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


class RegionConfig(ConfigSection):
    """The rectangular search region Omega, in metres: x runs east over ``length``, y north over ``width``."""

    length: float = Field(4096.0, gt=0)
    width: float = Field(4096.0, gt=0)


class CameraConfig(ConfigSection):
    """The downward camera: its field-of-view angle ties the footprint to the altitude."""

    fov_deg: float = Field(90.0, gt=0, lt=180)


class TreeConfig(ConfigSection):
    """The quad-tree: ``depth`` is the paper's eps; ``min_altitude`` is z0 (the leaves' altitude).

    When ``min_altitude`` is omitted it is derived from the camera: the altitude at which the
    square footprint of side 2 z tan(fov/2) just covers a leaf cell.
    """

    depth: int = Field(5, ge=1, le=MAX_DEPTH)
    min_altitude: float | None = Field(None, gt=0)


class TargetsConfig(ConfigSection):
    """The B moving targets (Eq. 2): constant velocity plus process noise Q = process_noise * I4."""

    count: int = Field(8, ge=1, le=100_000)
    speed: float = Field(5.0, ge=0)
    heading_deg: float | None = Field(
        None, description="initial heading (deg, anti-clockwise from east); None = random"
    )
    process_noise: float = Field(0.1, ge=0)
    border: Literal["reflect"] = "reflect"


class SensorConfig(ConfigSection):
    """Detections (Eq. 6): R = noise * I2, plus optional misses and false positives."""

    noise: float = Field(0.0, ge=0, description="u in R = u * I2 (m^2)")
    miss_probability: float = Field(0.0, ge=0, le=1)
    false_positive_rate: float = Field(
        0.0, ge=0, le=1, description="probability per MAV per step of one spurious detection"
    )

    @model_validator(mode="after")
    def _noise_for_false_positives(self) -> SensorConfig:
        # With u = 0 every detection claims an exact position; a false one of a target measured in the
        # same step would have to be fused with zero innovation variance (S = 0): undefined, not a result.
        if self.false_positive_rate > 0 and self.noise == 0:
            raise ValueError(
                f"false_positive_rate = {self.false_positive_rate} needs noise > 0 (noise = 0 makes "
                "every detection exact, so a false one cannot be weighed against a true one)"
            )
        return self


class MissionConfig(ConfigSection):
    """A (``mavs``), Gamma (``steps``), the start and the length of one step: both sides fly these."""

    mavs: int = Field(3, ge=1, le=1000)
    steps: int = Field(1000, ge=1, le=10_000_000, description="Gamma: the number of time steps")
    start: Literal["root", "leaves"] = "root"
    step_seconds: float = Field(1.0, gt=0, description="duration of one time step (target motion uses it)")


class SimulationConfig(ConfigSection):
    """Runs and seed: the seed also names the emulator's tracks, so a live mission can be compared with
    ``gcs simulate`` of the same file."""

    runs: int = Field(1, ge=1, le=1_000_000)
    seed: int = Field(0, ge=0)
    workers: int = Field(1, ge=1, le=256)


class OriginConfig(ConfigSection):
    """WGS-84 position of the region's south-west corner: local (0, 0, 0), x east, y north, z up.

    ``alt`` is the ground's altitude above mean sea level (the world is flat: targets move at z = 0
    and vehicles take off from it).  The default is PX4 SITL's default home (Zurich).
    """

    lat: float = Field(47.397742, ge=-89.0, le=89.0)
    lon: float = Field(8.545594, ge=-180.0, le=180.0)
    alt: float = Field(488.0, ge=-500.0, le=9000.0)


class SharedConfig(ConfigSection):
    """The sections both programs read; every one has the paper's Section V defaults."""

    region: RegionConfig = RegionConfig()
    camera: CameraConfig = CameraConfig()
    tree: TreeConfig = TreeConfig()
    targets: TargetsConfig = TargetsConfig()
    sensor: SensorConfig = SensorConfig()
    mission: MissionConfig = MissionConfig()
    simulation: SimulationConfig = SimulationConfig()
    origin: OriginConfig = OriginConfig()

    @property
    def z0(self) -> float:
        """Lowest altitude: explicit, or the one at which the camera footprint covers a leaf cell."""
        if self.tree.min_altitude is not None:
            return self.tree.min_altitude
        leaves = 2 ** (self.tree.depth - 1)
        side = max(self.region.length, self.region.width) / leaves
        return side / (2.0 * math.tan(math.radians(self.camera.fov_deg) / 2.0))

    def tree_geometry(self) -> QuadTree:
        return QuadTree(eps=self.tree.depth, length=self.region.length, width=self.region.width, z0=self.z0)

    def target_model(self) -> TargetModel:
        """The targets' motion (Eq. 2): the same for the offline world, the emulator's and the tracker's."""
        t = self.targets
        return TargetModel(
            count=t.count,
            length=self.region.length,
            width=self.region.width,
            speed=t.speed,
            heading_deg=t.heading_deg,
            process_noise=t.process_noise,
        )

    def sensor_model(self) -> SensorModel:
        """The detections' noise, misses and false positives (Eq. 6)."""
        s = self.sensor
        return SensorModel(
            noise=s.noise, miss_probability=s.miss_probability, false_positive_rate=s.false_positive_rate
        )


# ---------------------------------------------------------------------------------- loading
def describe_errors(err: ValidationError, source: str = "", overridden: dict[str, str] | None = None) -> str:
    """One line per problem: ``<where>: <field> = <value>: <reason>``.

    ``where`` is the config file, or the command-line flag when ``overridden`` maps the field's
    dotted name to the flag that set it.
    """
    lines = []
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"]) or "(top level)"
        origin = (overridden or {}).get(loc) or source
        prefix = f"{origin}: " if origin else ""
        reason = e["msg"]
        if e["type"] == "extra_forbidden":
            reason = "unknown key"
        value = e.get("input")
        shown = "" if isinstance(value, dict) else f" = {value!r}"
        lines.append(f"{prefix}{loc}{shown}: {reason}")
    return "\n".join(lines)


def load_toml(path: Path) -> dict[str, Any]:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such config file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror}") from None


def set_dotted(data: dict[str, Any], dotted: str, value: Any) -> None:
    """Set ``data['a']['b'] = value`` for ``dotted = 'a.b'``, creating sections as needed."""
    *sections, key = dotted.split(".")
    node = data
    for s in sections:
        node = node.setdefault(s, {})
        if not isinstance(node, dict):
            raise ConfigError(f"{dotted}: '{s}' is not a section")
    node[key] = value


Root = TypeVar("Root", bound=SharedConfig)


def load_sections(
    model: type[Root],
    path: Path | str | None = None,
    overrides: dict[str, Any] | None = None,
    flags: dict[str, str] | None = None,
    default: Path = LIVE_DEFAULT_CONFIG,
) -> Root:
    """Load ``path`` (or ``default``) as ``model``: apply dotted ``overrides``, validate.

    The top-level sections of :data:`FILE_SECTIONS` that ``model`` does not declare belong to the
    other program and are passed over; ``flags`` names the command-line flag behind each override,
    for error messages.  Raises :class:`ConfigError` with a readable message for any problem.
    """
    source = Path(path) if path is not None else default
    data = load_toml(source)
    applied = {}
    for dotted, value in (overrides or {}).items():
        if value is not None:
            set_dotted(data, dotted, value)
            applied[dotted] = (flags or {}).get(dotted, dotted)
    try:
        return validate_sections(model, data)
    except ValidationError as err:
        raise ConfigError(describe_errors(err, str(source), applied)) from None


def validate_sections(model: type[Root], data: dict[str, Any]) -> Root:
    """``data`` (a whole mission file's tables) as ``model``, passing over the other program's sections.

    Also what reads a config back from a mission log, which may hold sections a newer or older
    version of the other program wrote.  Raises pydantic's ``ValidationError``.
    """
    foreign = FILE_SECTIONS - model.model_fields.keys()
    return model.model_validate({key: value for key, value in data.items() if key not in foreign})
