"""Bad configuration: every node validates its parameters at start-up, one clear message, exit code 2."""
from __future__ import annotations

import subprocess

import pytest

from cell_processes import node_cmd

CASES = [   # (node, parameters, words the message must contain)
    ("controller_node", ["algorithm:=silc_mpc", "preset:=''", "q:=[1.0,-0.5,1.0]", "s:=[0.1,0.1]", "r:=[0.1,0.1]"],
     "weight q must be finite and nonnegative"),
    ("controller_node", ["algorithm:=silc_mpc", "preset:=''", "q:=[1.0,1.0,1.0]", "s:=[0.1,-0.1]", "r:=[0.1,0.1]"],
     "weight s must be finite and nonnegative"),
    ("controller_node", ["n_mpc:=-1"], "n_mpc must be at least 1"),
    ("controller_node", ["n_mpc:=3"], "n_mpc=3 but the weights have horizon 2"),
    ("controller_node", ["kernel:=[0.0,1.0,0.0,1.0,-4.0,1.0,0.0,1.0,0.0]"], "negative taps"),
    ("printer_node", ["kernel:=[0.0,1.0,0.0,1.0,.nan,1.0,0.0,1.0,0.0]"], "must be a list of finite numbers"),
    ("printer_node", ["kernel:=[1.0,1.0,.inf,1.0,1.0,1.0,1.0,1.0,1.0]"], "must be a list of finite numbers"),
    ("printer_node", ["kernel_sigma_x_px:=-0.5"], "kernel_sigma_x_px must be positive"),
    ("printer_node", ["kernel_offset:=[1.0,2.0]"], "kernel_offset has 2 taps"),
    ("printer_node", ["rows:=4096", "cols:=4096", "kernel_size:=41"], "of memory available"),
    ("printer_node", ["rows:=100000", "cols:=100000"], "100000x100000"),
    ("controller_node", ["rows:=4096", "cols:=4096", "kernel_size:=41"], "of memory available"),
    ("printer_node", ["min_pulse_us:=3000.0", "max_pulse_us:=1000.0"], "pulse-width limits must satisfy"),
    ("controller_node", ["min_pulse_us:=500.0", "max_pulse_us:=500.0"], "pulse-width limits must satisfy"),
    ("controller_node", ["preset:=test9"], "parameter preset must be one of"),
    ("controller_node", ["algorithm:=pid"], "parameter algorithm must be one of"),
    ("controller_node", ["max_scan_abs_nm:=-1.0"], "max_scan_abs_nm must be positive"),
    ("printer_node", ["noise_mode:=gaussian"], "parameter noise_mode must be one of"),
    ("printer_node", ["seed:=1.5"], "parameter seed must be of type int"),
    ("supervisor_node", ["layers:=0"], "layers must be at least 1"),
    ("supervisor_node", ["pace_s:=-1.0"], "pace_s must be nonnegative"),
    ("supervisor_node", ["job_id:=bad;id"], "must match"),
    ("printer_node", ["sead:=3"], "unknown parameter 'sead'; did you mean 'seed'?"),
    ("controller_node", ["presett:=test2"], "unknown parameter 'presett'; did you mean 'preset'?"),
    ("supervisor_node", ["pace:=1.0"], "unknown parameter 'pace'; did you mean 'pace_s'?"),
]


def _ros_args(params: list[str]) -> list[str]:
    return [a for p in params for a in ("-p", p)]


def _one_error_line(node: str, words: str, err: str) -> None:
    lines = [line for line in err.splitlines() if "parameter error" in line]
    assert len(lines) == 1 and lines[0].startswith(f"{node}: parameter error: ") and words in lines[0], err


@pytest.mark.parametrize("index", range(len(CASES)), ids=[f"{c[0]}:{' '.join(c[1])}"[:60] for c in CASES])
def test_bad_parameter_exits_2_with_a_clear_message(ros_domain, capfd, index):
    """Every case through the node's own ``main`` (its entry point's code path: rcl's argument parsing, the
    parameter declarations, the job's validation), in this process: a node process costs a second of CPU."""
    import importlib
    node, params, words = CASES[index]
    main = importlib.import_module(f"silc_ros.ros.{node}").main
    code = main(["--ros-args", "--log-level", "info", *_ros_args(params)])
    assert code == 2, (code, capfd.readouterr().err)
    _one_error_line(node, words, capfd.readouterr().err)


#: One case of each node as a process of its own: the exit status a launcher sees.
PROCESS_CASES = [next(i for i, case in enumerate(CASES) if case[0] == node)
                 for node in ("printer_node", "controller_node", "supervisor_node")]


def test_bad_parameter_process_exits_2_with_one_line(ros_env):
    procs = [(CASES[i], subprocess.Popen(node_cmd(CASES[i][0], *_ros_args(CASES[i][1])), env=ros_env,
                                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
             for i in PROCESS_CASES]
    try:
        for (node, _params, words), proc in procs:
            _out, err = proc.communicate(timeout=120)
            assert proc.returncode == 2, (node, proc.returncode, err)
            _one_error_line(node, words, err)
            assert "Traceback" not in err, err
    finally:
        for _case, proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait()


@pytest.mark.parametrize("text,words", [
    ("printer_node:\n  ros__parameters:\n    sead: 3\n",
     "parameter error: unknown parameter 'sead'; did you mean 'seed'?"),
    ("printer_node:\n  ros__parameters:\n    seed: [1,\n", "line 4: not valid YAML"),
    ("seed: 3\n", "is not ROS 2 parameter YAML"),
])
def test_params_file_typo_or_malformed_is_one_line_exit_2(text, words, ros_env, tmp_path):
    path = tmp_path / "params.yaml"
    path.write_text(text)
    out = subprocess.run(node_cmd("printer_node") [:3] + ["--params-file", str(path)], env=ros_env,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2, out
    assert len(out.stderr.strip().splitlines()) == 1, out.stderr
    assert words in out.stderr and "Traceback" not in out.stderr, out.stderr


@pytest.mark.parametrize("args,words", [
    (["--grid", "4x4"], "--grid 4x4: kernel (5, 5) does not fit the 4x4 grid"),
    (["--printer-param", "kernel_sigma_x_px:=-0.5"], "kernel_sigma_x_px must be positive"),
])
def test_silc_cell_configuration_error_is_one_line_without_resume(args, words, ros_env, tmp_path):
    from cell_processes import REPO, cell_cmd
    res = subprocess.run(cell_cmd("--layers", "3", "--grid", "24x24", "--bag", str(tmp_path / "bag"), "--no-report",
                                  *args), cwd=REPO, env=ros_env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 2, res.stdout + res.stderr
    errors = [line for line in res.stderr.splitlines() if words in line]
    assert errors, res.stderr
    if args[0] == "--grid":                 # caught before any process starts: exactly that one line
        assert res.stderr.strip() == f"silc-cell: {words}" and not res.stdout, res.stdout + res.stderr
    assert "--resume" not in res.stdout + res.stderr and "Traceback" not in res.stderr, res.stdout + res.stderr
