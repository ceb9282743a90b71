"""Config refusal (exit 2, one line per problem, no traceback) and the `gcs simulate` command line."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from gcs.config import load_config
from vehicles.core.config import ConfigError

pytestmark = pytest.mark.e2e

ROOT = Path(__file__).resolve().parents[2]


def gcs(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "gcs.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
        check=False,
    )


def test_paper_config_is_section_v():
    cfg = load_config(ROOT / "config" / "paper.toml")
    assert (cfg.region.length, cfg.region.width) == (4096.0, 4096.0)
    assert cfg.mission.steps == 1000 and cfg.tree.depth == 5 and cfg.mission.start == "root"
    assert cfg.targets.process_noise == 0.1 and cfg.tracker.process_noise == 1.0 and cfg.targets.speed == 5.0
    assert cfg.tree_geometry().kappa == 341


@pytest.mark.parametrize(
    "toml,field,reason",
    [
        ("[tree]\ndepth = 0\n", "tree.depth", "greater than or equal to 1"),
        ("[tree]\ndepth = 10\n", "tree.depth", "less than or equal to 9"),
        ("[planner]\nalpha = 1.5\n", "planner.alpha", "less than or equal to 1"),
        ("[sensor]\nnoise = -1.0\n", "sensor.noise", "greater than or equal to 0"),
        ("[simulation]\nruns = 0\n", "simulation.runs", "greater than or equal to 1"),
        ("[mission]\nsteps = 0\n", "mission.steps", "greater than or equal to 1"),
        ("[mission]\nmavz = 3\n", "mission.mavz", "unknown key"),
        ("[colour]\nred = 1\n", "colour", "unknown key"),
        ('[mission]\nmavs = "three"\n', "mission.mavs", "valid integer"),
        ("[targets]\ncount = 2.5\n", "targets.count", "valid integer"),
        ('[mission]\nstart = "middle"\n', "mission.start", "'root' or 'leaves'"),
    ],
)
def test_bad_config_files_are_refused_with_the_field_and_the_reason(tmp_path, toml, field, reason):
    path = tmp_path / "bad.toml"
    path.write_text(toml)
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert field in str(err.value) and reason in str(err.value) and str(path) in str(err.value)


def test_unreadable_and_malformed_files_are_refused(tmp_path):
    with pytest.raises(ConfigError, match="no such config file"):
        load_config(tmp_path / "missing.toml")
    (tmp_path / "broken.toml").write_text("[tree\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(tmp_path / "broken.toml")


@pytest.mark.parametrize(
    "flags,message",
    [
        (["--depth", "0"], "--depth: tree.depth = 0"),
        (["--alpha", "-0.1"], "--alpha: planner.alpha = -0.1"),
        (["--noise", "-3"], "--noise: sensor.noise = -3.0"),
        (["--runs", "0"], "--runs: simulation.runs = 0"),
        (["--steps", "0"], "--steps: mission.steps = 0"),
    ],
)
def test_bad_flags_exit_2_with_one_line_and_no_traceback(flags, message):
    out = gcs("simulate", *flags)
    assert out.returncode == 2
    assert out.stdout == ""
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in out.stderr


def test_unknown_planner_and_bad_file_from_the_command_line(tmp_path):
    out = gcs("simulate", "--planner", "nope")
    assert out.returncode == 2 and "invalid choice" in out.stderr
    path = tmp_path / "c.toml"
    path.write_text('[planner]\nname = "nope"\n')
    out = gcs("simulate", "--config", str(path))
    assert out.returncode == 2 and "planner.name" in out.stderr and "Traceback" not in out.stderr


def test_simulate_json_is_one_object_identical_for_any_worker_count():
    args = [
        "simulate",
        "--runs",
        "6",
        "--steps",
        "80",
        "--mavs",
        "2",
        "--targets",
        "5",
        "--alpha",
        "0.2",
        "--depth",
        "4",
        "--noise",
        "5",
        "--start",
        "leaves",
        "--seed",
        "11",
        "--json",
    ]
    one = gcs(*args, "--workers", "1")
    two = gcs(*args, "--workers", "2")
    assert one.returncode == 0, one.stderr
    assert one.stdout == two.stdout
    data = json.loads(one.stdout)
    for key in ("g", "g_std", "upsilon", "psi", "cost", "depth_share", "runs", "planner", "parameters"):
        assert key in data
    p = data["parameters"]
    assert (
        p["mavs"],
        p["targets"],
        p["alpha"],
        p["depth"],
        p["steps"],
        p["noise"],
        p["start"],
        p["seed"],
    ) == (2, 5, 0.2, 4, 80, 5.0, "leaves", 11)
    assert data["runs"] == 6 and data["planner"] == "paper" and len(data["depth_share"]) == 4
    assert sum(data["depth_share"]) == pytest.approx(1.0) and 0 <= data["g"] <= 1


def test_simulate_human_summary():
    out = gcs("simulate", "--runs", "2", "--steps", "50")
    assert out.returncode == 0
    assert "g        =" in out.stdout and "observed target-steps by depth" in out.stdout
