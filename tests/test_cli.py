"""The command line, through main() and as an installed console script."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from taskspace_fsmc.cli import main
from taskspace_fsmc.robots import load_robot


def run(argv, capsys):
    code = main(argv)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_inspect_json_matches_api(capsys):
    code, out, _ = run(["inspect", "--robot", "two_link", "--q", "0.3,1.2", "--qd", "0.1,-0.2",
                        "--json"], capsys)
    assert code == 0
    data = json.loads(out)
    terms = load_robot("two_link").task_model().evaluate(np.array([0.3, 1.2]),
                                                         np.array([0.1, -0.2]))
    for key in ("x", "J", "Jdot_qd", "M", "h", "D_x", "H_x"):
        assert np.allclose(data[key], getattr(terms, key)), key


def test_inspect_text_for_a_spatial_arm(capsys):
    code, out, _ = run(["inspect", "--robot", "ur5", "--q", "0,-1,1,0,1,0"], capsys)
    assert code == 0 and "D_x =" in out


@pytest.mark.parametrize("argv, fragment", [
    (["inspect", "--robot", "two_link", "--q", "0.3"], "q must have shape (2,)"),
    (["inspect", "--robot", "two_link", "--q", "0.3,abc"], "comma-separated numbers"),
    (["inspect", "--robot", "two_link", "--q", "0.3,nan"], "finite"),
    (["inspect", "--robot", "nowhere", "--q", "0"], "no robot named 'nowhere'"),
    (["inspect", "--robot", "two_link", "--frame", "hand", "--q", "0,1"], "frames that exist"),
    (["inspect", "--robot", "two_link", "--axes", "xyz", "--q", "0,1"], "only 2 joints"),
    (["inspect", "--q", "0,1"], "required"),
    (["reproduce"], "required: --out"),
    (["reproduce", "--out", "x", "--duration", "abc"], "invalid float"),
    (["reproduce", "--out", "x", "--duration", "0.5"], "--duration"),
    (["frobnicate"], "invalid choice"),
])
def test_bad_arguments_exit_2_with_one_line(argv, fragment, capsys):
    code, out, err = run(argv, capsys)
    assert code == 2
    assert fragment in err
    assert len(err.strip().splitlines()) == 1, err


def test_help_for_every_command():
    for argv in (["--help"], ["reproduce", "--help"], ["inspect", "--help"]):
        with pytest.raises(SystemExit) as info:
            main(argv)
        assert info.value.code == 0


def test_reproduce_short_run_writes_outputs(tmp_path, capsys):
    code, out, _ = run(["reproduce", "--out", str(tmp_path), "--duration", "1.5", "--budget",
                        "8", "--population", "4", "--workers", "1"], capsys)
    assert code == 0
    data = json.loads((tmp_path / "metrics.json").read_text())
    assert {"smc", "fsmc", "ofsmc", "step3_table_ii", "step3_table_iii"} <= set(data["steps"])
    assert data["tuning"]["ofsmc"]["nfev"] == 8
    assert data["steps"]["ofsmc"]["gains"] == data["tuning"]["ofsmc"]["gains"]
    # Step 3's headline is tuned on the default cost, the paper's cost beside it
    assert data["tuning"]["ofsmc"]["cost_name"] == "default"
    assert data["tuning"]["ofsmc_paper"]["cost_name"] == "paper"
    assert data["steps"]["ofsmc_paper"]["gains"] == data["tuning"]["ofsmc_paper"]["gains"]
    for tuned in data["tuning"].values():
        for bound in tuned["binding_bounds"]:
            assert bound["side"] in ("low", "high")
            assert bound["source"] in ("stability conditions", "search box")
            assert bound["name"] in tuned["search_box"]["names"]
    keys = {"max_abs_error_m", "max_abs_error_after_settling_m", "mrse_m", "convergence_time_s",
            "rms_torque_Nm", "peak_torque_Nm", "chattering_index", "stability"}
    for step in data["steps"].values():
        assert keys <= set(step)
    for key in ("trajectory", "initial_q_rad", "duration_s", "dt_s", "integrator",
                "challenging_disturbance", "constant_disturbance_N"):
        assert key in data["scenario"]
    assert data["scenario"]["duration_s"] == 1.5
    report = (tmp_path / "report.md").read_text()
    for fig in ("fig3", "fig4", "fig5", "fig6", "fig7", "fig9", "fig10", "fig11"):
        assert fig in report
        assert list(tmp_path.glob(f"{fig}_*.png")), fig
    assert ("## Step 3: FSMC with our default-cost SAMBA gains under the challenging "
            "disturbance") in report
    assert (tmp_path / "step3_torque_overlay.png").is_file()
    assert "(step3_torque_overlay.png)" in report
    tuning = report[report.index("## Step 3 tuning"):report.index("## Chattering")]
    rows = [line for line in tuning.splitlines() if line.startswith("| ours")
            or line.startswith("| the paper's")]
    # whose gains, with which cost; each row with its peak torque against the 2000 N m limit
    assert [r.split(" | ")[0] for r in rows] == [
        "| ours, SAMBA on the default cost (Step 3's headline)",
        "| ours, SAMBA on the paper's cost (MRSE alone)",
        "| the paper's Table II (Step 2's gains)",
        "| the paper's Table III (the paper's SAMBA)"]
    assert all(r.count("/ 2000") == 2 for r in rows)
    assert "- Default cost (the headline): MRSE" in tuning
    assert "- The paper's cost: MRSE" in tuning
    assert "bounds that bind" in tuning or "no bound binds" in tuning
    assert not list(tmp_path.glob(".*.tmp"))


@pytest.mark.skipif(shutil.which("taskspace-fsmc") is None
                    and not (sys.prefix and shutil.which("taskspace-fsmc",
                                                         path=f"{sys.prefix}/bin")),
                    reason="console script not installed")
def test_console_script_one_line_error():
    exe = shutil.which("taskspace-fsmc") or shutil.which("taskspace-fsmc",
                                                         path=f"{sys.prefix}/bin")
    proc = subprocess.run([exe, "inspect", "--robot", "two_link", "--q", "1"],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


SIM_KEYS = {"max_abs_error_m", "max_abs_error_after_settling_m", "mrse_m", "convergence_time_s",
            "rms_torque_Nm", "peak_torque_Nm", "chattering_index", "stability", "effort",
            "singularity"}


def test_simulate_defaults_run_on_any_arm(tmp_path, capsys):
    code, out, _ = run(["simulate", "--robot", "ur5", "--duration", "1.5", "--out",
                        str(tmp_path), "--html", str(tmp_path / "ur5.html")], capsys)
    assert code == 0, out
    assert (tmp_path / "ur5.html").stat().st_size > 1e6
    data = json.loads((tmp_path / "metrics.json").read_text())
    assert SIM_KEYS <= set(data)
    assert len(data["rms_torque_Nm"]) == 6 and len(data["max_abs_error_m"]) == 3
    for fig in ("trajectory", "errors", "torques", "sliding", "disturbance"):
        assert (tmp_path / f"{fig}.png").stat().st_size > 1000


def test_simulate_with_files(tmp_path, capsys):
    gains = tmp_path / "gains.json"
    gains.write_text(json.dumps({"controller": "fsmc", "gains": {
        "lam": [50, 100], "K": [100, 200], "A": [[90, 0], [0, 100]], "gamma1": 0.5,
        "gamma2": 0.5}}))
    unc = tmp_path / "unc.json"
    unc.write_text(json.dumps({"model": {"mass_scale": 0.95},
                               "plant": {"viscous": 1.0, "position_noise_m": 1e-5}}))
    traj = tmp_path / "traj.csv"
    t = np.linspace(0, 2, 21)
    np.savetxt(traj, np.column_stack([t, 0.9 + 0.05 * np.sin(t), 0.9 + 0.05 * np.cos(t)]),
               delimiter=",", header="t,x,z", comments="")
    code, out, err = run(["simulate", "--robot", "two_link", "--gains", str(gains),
                          "--uncertainty", str(unc), "--trajectory", str(traj),
                          "--q0", "0.2,1.4", "--duration", "2", "--out",
                          str(tmp_path / "o")], capsys)
    assert code == 0, err
    data = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert data["gains"]["K"] == [100.0, 200.0]
    assert data["scenario"]["trajectory"]["type"] == "tabulated"
    assert data["scenario"]["plant_effects"]["viscous"] == 1.0


@pytest.mark.parametrize("extra, fragment", [
    (["--frame", "hand"], "frames that exist"),
    (["--task", "xq"], "task axes"),
    (["--controller", "pid"], "invalid choice"),
    (["--gains", "/nonexistent.json"], "cannot read gains file"),
    (["--uncertainty", "/nonexistent.json"], "cannot read uncertainty file"),
    (["--trajectory", "spiral"], "neither circle nor point-to-point"),
    (["--duration", "-1"], "duration_s must be finite and > 0"),
    (["--dt", "0"], "dt_s must be finite and > 0"),
    (["--q0", "0.1"], "q must have shape (2,)"),
    (["--robot", "ur5", "--task", "rz"], "no position axis"),
])
def test_simulate_bad_arguments(extra, fragment, tmp_path, capsys):
    code, _, err = run(["simulate", "--out", str(tmp_path), *extra], capsys)
    assert code == 2
    assert fragment in err, err
    assert len(err.strip().splitlines()) == 1


def test_simulate_gains_file_for_another_controller(tmp_path, capsys):
    gains = tmp_path / "g.json"
    gains.write_text(json.dumps({"controller": "smc", "gains": {"lam": [1, 1], "K": [1, 1],
                                                                "A": [1, 1]}}))
    code, _, err = run(["simulate", "--gains", str(gains), "--controller", "fsmc", "--out",
                        str(tmp_path)], capsys)
    assert code == 2 and "holds smc gains" in err
    # without --controller, the file's controller runs
    code, out, _ = run(["simulate", "--gains", str(gains), "--duration", "0.5", "--out",
                        str(tmp_path / "smc")], capsys)
    assert code == 0 and "smc" in out
