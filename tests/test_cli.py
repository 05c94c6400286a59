"""The ``tuning simulate`` command: output, JSON schema, overrides and one-line errors."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tuning.cli import main

from conftest import PAPER


def run(*args):
    p = subprocess.run(
        [sys.executable, "-m", "tuning.cli", *args], capture_output=True, text=True, timeout=300
    )
    return p.returncode, p.stdout, p.stderr


def test_json_document(capsys):
    assert main(["simulate", str(PAPER), "--scenario", "1", "--controller", "P", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["scenario"] == "1"
    p = doc["controllers"]["P"]
    assert p["gains"] == {"kc": 98500.0, "ti": None, "td": None}
    assert p["settling_time"] is None  # never enters the +-5 % band (Table 4: "--")
    for key in (
        "overshoot",
        "peak_time",
        "rise_time",
        "steady_state_error",
        "ise",
        "iae",
        "itse",
        "itae",
        "max_force",
    ):
        assert isinstance(p[key], float), key
    # closed form: e_ss = r / (1 + Kc/Ks); y(inf) from an LU solve of the 7-state loop, whose
    # componentwise amplification of rounding is ~5 (the normwise 4e9 only reflects scaling):
    # ~5 · 21 · eps ≈ 2e-14 relative, 1e-9 is far from any CPU's rounding
    assert p["steady_state_error"] == pytest.approx(0.05 / (1 + 98500 / 14671), rel=1e-9)


def test_set_override_changes_the_plant(capsys):
    main(["simulate", str(PAPER), "--controller", "P", "--json", "--set", "plant.ks=20000"])
    p = json.loads(capsys.readouterr().out)["controllers"]["P"]
    assert p["steady_state_error"] == pytest.approx(0.05 / (1 + 98500 / 20000), rel=1e-9)


def test_quoted_controller_override(capsys):
    main(
        [
            "simulate",
            str(PAPER),
            "--controller",
            "PI(ZN)",
            "--json",
            "--set",
            'controllers."PI(ZN)".kc=1e5',
        ]
    )
    assert json.loads(capsys.readouterr().out)["controllers"]["PI(ZN)"]["gains"]["kc"] == 1e5


def test_open_loop_scenario(capsys):
    assert main(["simulate", str(PAPER), "--scenario", "A", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    # an LU solve of the 4-state plant, componentwise amplification ~3: ~3 · 12 · eps ≈ 8e-15
    assert doc["open_loop"]["steady_state"] == pytest.approx(3500 / 14671, rel=1e-12)


def test_table_output(capsys):
    main(["simulate", str(PAPER), "--controller", "P", "--controller", "IMC"])
    out = capsys.readouterr().out
    assert "overshoot %" in out and "ISE" in out and "—" in out


@pytest.mark.slow
def test_plots_are_written(tmp_path):
    code, _, err = run("simulate", str(PAPER), "--plot", str(tmp_path))
    assert code == 0, err
    files = sorted(f.name for f in tmp_path.glob("*.png"))
    assert files == ["scenario-1-group1.png", "scenario-1-group2.png", "scenario-1-group3.png"]
    code, _, err = run("simulate", str(PAPER), "--scenario", "C", "--plot", str(tmp_path))
    assert code == 0 and (tmp_path / "scenario-C.png").stat().st_size > 10_000


BAD = [
    (["--set", "plant.ms=-243"], "plant.ms must be a finite number > 0"),
    (["--set", "plant.mss=243"], "did you mean 'ms'"),
    (["--set", "actuator.tau=0"], "actuator.tau must be a finite number > 0"),
    (["--set", "sensor.tau=-30"], "sensor.tau must be a finite number > 0"),
    (["--set", "simulation.dt=0"], "simulation.dt must be a finite number > 0"),
    (["--set", "actuator.tau=1e-12"], "the simulation cannot resolve it"),
    (["--set", "simulation.dt=400"], "horizon must be larger than dt"),
    (["--set", "plant.ks='stiff'"], "plant.ks must be a finite number > 0 (got 'stiff')"),
    (["--scenario", "3"], "unknown scenario '3'"),
    (["--controller", "PID(Z-N)"], "did you mean 'PID(ZN)'"),
    (["--set", "nonsense"], "--set needs KEY=VALUE"),
    (["--frobnicate"], "unrecognized arguments"),
]


@pytest.mark.parametrize("extra,message", BAD)
def test_bad_input_is_one_line_exit_2(extra, message):
    code, out, err = run("simulate", str(PAPER), *extra)
    assert code == 2
    assert message in err
    assert len(err.strip().splitlines()) == 1, err
    assert "Traceback" not in err


def test_missing_and_malformed_config(tmp_path):
    code, _, err = run("simulate", str(tmp_path / "nope.toml"))
    assert code == 2 and "not found" in err
    bad = tmp_path / "bad.toml"
    bad.write_text("[plant\nms = 1\n")
    code, _, err = run("simulate", str(bad))
    assert code == 2 and "not valid TOML" in err and len(err.strip().splitlines()) == 1


def test_debug_shows_the_traceback():
    code, _, err = run("--debug", "simulate", str(PAPER), "--set", "plant.ms=-1")
    assert code != 0 and "Traceback" in err


def test_a_config_controller_that_fails_never_loses_the_tuning(tmp_path, capsys):
    # 1/s with an IMC: the IMC is refused (not a stable plant), the tuned PID is shown and saved
    cfg = Path(__file__).parent / "integrator_with_imc.toml"
    code = main(["tune", str(cfg), "--tuner", "random", "--budget", "32", "--out", str(tmp_path)])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "random on ise" in out and "tuned(random)" in out
    assert "controller 'IMC' not shown: IMC needs a stable plant" in err
    assert (tmp_path / "result.json").exists()


@pytest.mark.parametrize(
    "args",
    [
        ["simulate", str(PAPER), "--plot", "/dev/null"],
        [
            "compare",
            str(PAPER),
            "--tuners",
            "random",
            "--seeds",
            "1",
            "--budget",
            "8",
            "--out",
            "/dev/null",
        ],
    ],
)
def test_output_directory_that_is_a_file_is_one_line(args):
    code, _, err = run(*args)
    assert code == 2 and "is a file, not a directory" in err and len(err.splitlines()) == 1


def test_a_loop_without_actuator_needs_a_derivative_filter(tmp_path):
    cfg = tmp_path / "tf.toml"
    cfg.write_text(
        '[plant]\nkind = "tf"\nnum = [1.0]\nden = [1.0, 3.0, 3.0, 1.0]\n'
        '[actuator]\nkind = "none"\n[sensor]\nkind = "none"\n[scenarios.step]\nsetpoint = 1.0\n'
    )
    for tuner in ("de", "ga"):
        code, _, err = run("tune", str(cfg), "--tuner", tuner, "--budget", "60")
        assert code == 2 and "filter_n = 10" in err and len(err.splitlines()) == 1, err


@pytest.mark.parametrize(
    "args,message",
    [
        (["simulate", "/dev/zero"], "is not a regular file"),  # once read 24 GB
        (["tune", str(PAPER), "--budget", "8", "--jobs", "0"], "--jobs must be an integer >= 1"),
        (["compare", str(PAPER), "--seeds", "1000000000"], "seeds must be an integer in"),
        (["tune", "--resume", "/nonexistent-run", "--seed", "99"], "got --seed"),
    ],
)
def test_resources_and_ignored_flags_are_refused_in_one_line(args, message):
    code, _, err = run(*args)
    assert code == 2 and message in err and len(err.splitlines()) == 1, err


def test_a_fifo_as_config_does_not_hang(tmp_path):
    import os

    fifo = tmp_path / "config.toml"
    os.mkfifo(fifo)
    code, _, err = run("simulate", str(fifo))  # run() has a timeout: a hang fails the test
    assert code == 2 and "is not a regular file" in err


@pytest.mark.parametrize(
    "extra,message",
    [
        (["--tmax", "5"], "add --plot DIR"),
        (["--tmax", "0", "--plot", "/tmp/tuning-tmax-test"], "--tmax must be a time > 0"),
        (["--tmax", "nan", "--plot", "/tmp/tuning-tmax-test"], "--tmax must be a time > 0"),
    ],
)
def test_tmax_is_checked_before_anything_is_simulated(extra, message):
    code, out, err = run("simulate", str(PAPER), *extra)
    assert code == 2 and message in err and out == "", err


def test_the_cli_lists_the_same_default_tuners_as_the_session():
    from tuning import cli, session

    assert cli.DEFAULT_TUNERS == session.DEFAULT_TUNERS


def test_plugin_without_resume_is_refused():
    code, _, err = run("tune", str(PAPER), "--plugin", "x:y")
    assert code == 2 and "--plugin allows a resumed run's code" in err
