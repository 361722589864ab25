"""fes-sim: end to end (JSON keys, PNG), bad input -> one line + exit 2, --help tells the truth."""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fes_sim import cli, metrics  # noqa: E402

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def documented_metric_keys() -> list[str]:
    """Every key the fes_sim.metrics docstring lists (`name`; `..._x` continues the previous)."""
    keys: list[str] = []
    for name in re.findall(r"`([A-Za-z_.]+)`", metrics.__doc__):
        if name.startswith("..."):
            name = keys[-1].rsplit("_", 1)[0] + name[3:]
        if name not in keys:
            keys.append(name)
    return keys


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    env["AMENT_PREFIX_PATH"] = sys.prefix
    return env


def _run_cli(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "fes_sim.cli", *map(str, args)], env=_env(),
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def _main(capsys, *args) -> tuple[int, str, str]:
    """cli.main in-process -> (exit code, stdout, stderr); argparse's SystemExit included."""
    try:
        code = cli.main([str(a) for a in args])
    except SystemExit as exc:
        code = exc.code
    out = capsys.readouterr()
    return code, out.out, out.err


def test_docstring_key_parser_sees_the_known_keys():
    keys = documented_metric_keys()
    assert {"stood_up", "legs_body_weight_fraction_rising", "realtime_factor",
            "final_angles_deg"} <= set(keys)


def test_end_to_end_none_3s_writes_json_with_every_documented_key_and_png(tmp_path):
    js, png = tmp_path / "out.json", tmp_path / "out.png"
    r = _run_cli("--strategy", "none", "--duration", "3", "--json", js, "--plot", png)
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    assert r.stdout.startswith("strategy none:")
    data = json.loads(js.read_text())
    missing = [k for k in documented_metric_keys() if k not in data["metrics"]]
    assert not missing, f"metrics JSON lacks documented keys {missing}"
    assert data["metrics"]["duration_s"] == pytest.approx(3.0)
    assert data["config"]["strategy"] == "none" and data["config"]["ticks"] == 300
    assert data["config"]["rate_hz"] == 100.0 and data["config"]["seed"] == 0
    head = png.read_bytes()[:24]
    assert head[:8] == PNG_MAGIC
    width, height = int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
    assert (width, height) == (1300, 1700)


def _csv(tmp_path, text: str) -> Path:
    p = tmp_path / "ref.csv"
    p.write_text(text)
    return p


HEADER = "t_s,shoulder_x_m,shoulder_y_m,trunk_inclination_rad\n"
BAD_CSV = {
    "not_a_number": (HEADER + "0,-0.5,0.95,0\n0.5,abc,1.0,0.1\n", "is not a number"),
    "non_monotonic": (HEADER + "0,-0.5,0.95,0\n1.0,-0.4,1.0,0.1\n0.5,-0.3,1.1,0.2\n", "strictly increasing"),
    "nan_value": (HEADER + "0,-0.5,0.95,0\n0.5,nan,1.0,0.1\n", "finite"),
    "missing_column": ("t_s,shoulder_x_m,shoulder_y_m\n0,-0.5,0.95\n0.5,-0.4,1.0\n", "missing column"),
    "empty": ("", "empty"),
    "one_row": (HEADER + "0,-0.5,0.95,0\n", "at least 2"),
}


@pytest.mark.parametrize("case", sorted(BAD_CSV))
def test_bad_reference_csv_one_line_exit_2(tmp_path, capsys, case):
    text, needle = BAD_CSV[case]
    code, out, err = _main(capsys, "--duration", "0.1", "--reference-csv", _csv(tmp_path, text))
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("fes-sim: error:"), err
    assert needle in err
    assert out == ""


BAD_ARGS = {
    "unknown_strategy": (["--strategy", "magic"], "invalid choice"),
    "zero_duration": (["--duration", "0"], "must be > 0"),
    "negative_duration": (["--duration", "-1"], "must be > 0"),
    "nan_duration": (["--duration", "nan"], "finite"),
    "inf_rate": (["--rate-hz", "inf"], "finite"),
    "zero_rate": (["--rate-hz", "0"], "must be > 0"),
    "rate_not_whole_ms": (["--rate-hz", "300"], "whole number"),
    "rate_text": (["--rate-hz", "fast"], "not a number"),
    "duration_not_whole_ticks": (["--duration", "1.005"], "whole number of 10 ms ticks"),
    "one_tick": (["--duration", "0.01"], "at least 2"),
    "missing_csv": (["--reference-csv", "/nonexistent/ref.csv"], "No such file"),
    "negative_force_scale": (["--force-scale", "-0.1"], ">= 0"),
    "nan_force_scale": (["--force-scale", "nan"], "finite"),
    "bad_seed": (["--seed", "1.5"], "integer"),
    "plot_suffix": (["--plot", "out.xyz"], "unsupported file type"),
    "json_dir_missing": (["--json", "/nonexistent/dir/out.json"], "does not exist"),
    "unknown_option": (["--durration", "3"], "unrecognized"),
    "structure_without_chrelms": (["--strategy", "pdmr", "--chrelms-structure", "deficit"],
                                  "--chrelms-structure needs --strategy chrelms"),
    "unknown_structure": (["--strategy", "chrelms", "--chrelms-structure", "both"], "invalid choice"),
}


@pytest.mark.parametrize("case", sorted(BAD_ARGS))
def test_bad_arguments_one_line_exit_2(capsys, case):
    args, needle = BAD_ARGS[case]
    code, out, err = _main(capsys, *args)
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("fes-sim: error:"), err
    assert needle in err
    assert out == ""


def test_bad_input_as_a_process_has_no_traceback(tmp_path):
    for args in (["--strategy", "magic"], ["--rate-hz", "300"],
                 ["--reference-csv", _csv(tmp_path, BAD_CSV["non_monotonic"][0])]):
        r = _run_cli(*args, timeout=60)
        assert r.returncode == 2, (args, r.stderr)
        assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_unavailable_strategy_is_reported_cleanly(capsys, monkeypatch):
    import fes_controller_node.strategies as strategies

    def missing(name, **options):
        raise ModuleNotFoundError("No module named 'fes_controller_node.closed_loop'")
    monkeypatch.setattr(strategies, "make_strategy", missing)
    code, out, err = _main(capsys, "--strategy", "pdmr", "--duration", "0.1")
    assert code == 2 and err.count("\n") == 1
    assert "strategy 'pdmr' is not available" in err and "closed_loop" in err


def test_help_names_every_option_strategy_and_exit_status(capsys):
    code, out, _ = _main(capsys, "--help")
    assert code == 0
    text = " ".join(out.split())
    for opt in ("--strategy", "--duration", "--rate-hz", "--json", "--plot", "--reference-csv",
                "--force-scale", "--patient", "--chrelms-structure", "--seed", "--quiet"):
        assert opt in text
    from fes_controller_node.strategies import strategy_names
    for name in strategy_names():
        assert f"{name}:" in text
    assert "2 bad input" in text and "does not change the results" in text


def test_seed_does_not_change_results_as_help_says(tmp_path, capsys):
    results = []
    for seed in (0, 12345):
        js = tmp_path / f"s{seed}.json"
        code, _, err = _main(capsys, "--strategy", "open_loop", "--duration", "1.5", "--seed", seed,
                             "--json", js, "--quiet")
        assert code == 0, err
        m = json.loads(js.read_text())["metrics"]
        m.pop("realtime_factor")
        results.append(m)
    assert results[0] == results[1]


def test_force_scale_reaches_the_plant(tmp_path, capsys):
    out = {}
    for fs in ("0", "1.0"):
        js = tmp_path / f"f{fs}.json"
        code, _, err = _main(capsys, "--strategy", "open_loop", "--duration", "2.5", "--force-scale",
                             fs, "--json", js, "--quiet")
        assert code == 0, err
        out[fs] = json.loads(js.read_text())
    assert out["0"]["config"]["force_scale"] == 0.0 and out["1.0"]["config"]["force_scale"] == 1.0
    # open-loop stimulation with full-strength muscles extends the knee far more than with none
    knee_0 = out["0"]["metrics"]["final_angles_deg"]["knee"]
    knee_1 = out["1.0"]["metrics"]["final_angles_deg"]["knee"]
    assert knee_1 < knee_0 - 5.0


def test_chrelms_structure_reaches_the_strategy(tmp_path, capsys):
    """The deficit reading (default) stands with the legs carrying the body, the proportional
    one shares the load with the arms (MODEL.md "Strategies": legs 58 %, knee 23.5 deg)."""
    out = {}
    for structure in ("deficit", "proportional"):
        js = tmp_path / f"{structure}.json"
        code, _, err = _main(capsys, "--strategy", "chrelms", "--chrelms-structure", structure, "--json", js,
                             "--quiet")
        assert code == 0, err
        out[structure] = json.loads(js.read_text())
        assert out[structure]["config"]["chrelms_structure"] == structure
    deficit, proportional = out["deficit"]["metrics"], out["proportional"]["metrics"]
    assert deficit["legs_body_weight_fraction_standing"] >= 0.9 > 0.7 > proportional["legs_body_weight_fraction_standing"]
    assert deficit["final_angles_deg"]["knee"] <= 5.0 < 15.0 < proportional["final_angles_deg"]["knee"]


def test_reference_csv_is_used(tmp_path, capsys):
    from arm_model_node.reference import DEFAULT_SAMPLE_CSV
    js = tmp_path / "r.json"
    code, _, err = _main(capsys, "--duration", "1", "--reference-csv", DEFAULT_SAMPLE_CSV, "--json", js,
                         "--quiet")
    assert code == 0, err
    cfg = json.loads(js.read_text())["config"]
    assert cfg["reference"] == {"kind": "csv", "path": str(Path(DEFAULT_SAMPLE_CSV).resolve())}


def test_inverse_strategies_get_the_plant_parameters_and_the_tick_rate(capsys, monkeypatch):
    import fes_controller_node.strategies as strategies
    from fes_controller_node.strategy import NoStimulation
    seen = {}

    def spy(name, **options):
        seen[name] = options
        return NoStimulation()
    monkeypatch.setattr(strategies, "make_strategy", spy)
    code, _, err = _main(capsys, "--strategy", "pdmr", "--rate-hz", "50", "--duration", "0.1",
                         "--force-scale", "1.0", "--quiet")
    assert code == 0, err
    assert seen["pdmr"]["rate_hz"] == 50.0 and seen["pdmr"]["plant_params"].force_scale == 1.0
