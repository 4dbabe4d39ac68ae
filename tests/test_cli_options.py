"""The same option line means the same thing in every front end (silc-sim, silc-cell, silc-cell replay,
silc-cell ctl, silc-rmc), and a usage error is one line."""
from __future__ import annotations

import pytest

from msg_tools.cli import build_parser as msg_tools_parser
from silc_ros.cli import replay as cell_replay
from silc_ros.cli import rmc, sim
from silc_ros.cli.cell import build_parser as cell_parser
from silc_ros.cli.cell.ctl import build_ctl_parser
from silc_ros.cli.options import design_options, seed_list
from silc_ros.errors import InputError
from silc_ros.ros.replay_config import law_params

#: Each front end that takes the law options, with what its command line needs besides them.
LAW_TOOLS = {"silc-sim": (sim.build_parser, []), "silc-cell": (cell_parser, []),
             "silc-cell replay": (cell_replay.build_parser, ["bags/test4_seed0"])}
GRID_TOOLS = {"silc-sim": (sim.build_parser, []), "silc-cell": (cell_parser, []), "silc-rmc": (rmc.build_parser, [])}
NAMESPACE_TOOLS = {"silc-cell": (cell_parser, []), "silc-cell replay": (cell_replay.build_parser, ["BAG"]),
                   "silc-cell ctl": (build_ctl_parser, ["status"])}
ALL_TOOLS = {**LAW_TOOLS, **GRID_TOOLS, **NAMESPACE_TOOLS}


def parse(tool: dict, name: str, line: list[str]):
    build, required = tool[name]
    return build().parse_args(required + line)


@pytest.mark.parametrize("line", [
    ["--law", "ho_silc", "--q", "0.2", "0.98", "--s", "0.03", "--r", "0.01"],
    ["--law", "ho_silc", "--q", "0.2,0.98", "--s", "0.03", "--r", "0.01"],
    ["--controller", "ho_silc", "--q", "[0.2, 0.98]", "--s", "0.03", "--r", "0.01"],
    ["--algorithm", "silc_mpc", "--q", "0.58", "0.58,0.58", "--s", "0.021", "0.021", "--r", "0.007,0.007",
     "--terminal", "1", "--n-mpc", "2"],
    ["--test", "4", "--law", "silc_mpc_constrained"],
    ["--test", "test2"],
    ["--test", "5", "--terminal", "2"],
    [],
])
def test_the_law_options_mean_the_same_law_in_every_tool(line):
    meanings = {}
    for name in LAW_TOOLS:
        args = parse(LAW_TOOLS, name, line)
        options = design_options(args)
        meanings[name] = (options.preset, options.algorithm, options.q, options.s, options.r, options.terminal,
                          options.n_mpc,
                          tuple(law_params({k: getattr(args, k) for k in ("test", "algorithm", "q", "s", "r",
                                                                            "terminal", "n_mpc")})))
    assert len(set(meanings.values())) == 1, meanings


@pytest.mark.parametrize("line, message", [
    (["--test", "2", "--q", "1", "1", "--s", "1", "--r", "1", "--law", "ho_silc"], "either --test 2 or weights"),
    (["--law", "ho_silc", "--q", "1", "1"], "need all of --law, --q, --s and --r"),
    (["--q", "1", "1", "--s", "1", "--r", "1"], "need all of --law, --q, --s and --r"),
])
def test_a_law_that_is_no_law_is_refused_alike_in_every_tool(line, message):
    for name in LAW_TOOLS:
        with pytest.raises(InputError, match=message):
            design_options(parse(LAW_TOOLS, name, line))


def test_the_grid_is_rows_x_cols_everywhere_and_silc_rmc_keeps_rows_and_cols():
    for name in GRID_TOOLS:
        assert parse(GRID_TOOLS, name, ["--grid", "48x32"]).grid == (48, 32)
        assert parse(GRID_TOOLS, name, []).grid == (100, 100)
    assert rmc.build_parser().parse_args(["--rows", "48", "--cols", "32"]).grid == (48, 32)
    assert rmc.build_parser().parse_args(["--cols", "32"]).grid == (100, 32)


def test_seeds_and_tests_take_ranges_everywhere():
    for build in (sim.build_parser, rmc.build_parser):
        assert seed_list(build().parse_args(["--seeds", "0-2,5"])) == [0, 1, 2, 5]
        assert seed_list(build().parse_args(["--seed", "7"])) == [7]
    assert seed_list(sim.build_parser().parse_args([])) == [0]
    assert seed_list(rmc.build_parser().parse_args([]), [0, 1, 2]) == [0, 1, 2]
    assert cell_parser().parse_args(["--seed", "7"]).seed == 7
    assert rmc.build_parser().parse_args(["--tests", "1-3"]).tests == [1, 2, 3]
    assert sim.build_parser().parse_args(["--compare", "1-3"]).compare == [1, 2, 3]


@pytest.mark.parametrize("line", [["--namespace", "cell1"], ["--ros-args", "-r", "__ns:=/cell1"],
                                  ["--ros-args", "--remap", "__ns:=/cell1", "--"]])
def test_a_namespace_is_given_as_ros2cli_takes_it_or_with_namespace(line):
    for name in NAMESPACE_TOOLS:
        assert parse(NAMESPACE_TOOLS, name, line).namespace == "cell1"


@pytest.mark.parametrize("name", sorted(ALL_TOOLS))
def test_usage_errors_are_one_line_and_long_options_are_never_abbreviated(name, capsys):
    build, required = ALL_TOOLS[name]
    for line in (["--gri", "4x4"], ["--no-such-option"], ["--grid", "4by4"], ["--ros-args", "-p", "a:=1"]):
        with pytest.raises(SystemExit) as exit_info:
            build().parse_args(required + line)
        err = capsys.readouterr().err
        assert exit_info.value.code == 2
        assert err.count("\n") == 1 and err.startswith(f"{name}: error: ") and f"see: {name} --help" in err, err


def test_msg_tools_usage_errors_are_one_line(capsys):
    for line in (["info", "--sor"], ["lifecycle", "get"], []):
        with pytest.raises(SystemExit) as exit_info:
            msg_tools_parser().parse_args(line)
        err = capsys.readouterr().err
        assert exit_info.value.code == 2 and err.count("\n") == 1 and "--help" in err, err


def test_a_printer_option_is_in_every_tool_kept_by_resume_and_reaches_the_printer(tmp_path):
    from pathlib import Path

    from silc_ros.cell.jobdir import JobDir
    from silc_ros.cli.cell.job import JOB_OPTIONS, apply_run_defaults
    from silc_ros.cli.cell.launch import cell_commands
    from silc_ros.cli.options import printer_option_names, printer_options
    from silc_ros.model.plant import PrinterConfig
    assert set(printer_option_names()) <= set(JOB_OPTIONS)
    for build in (sim.build_parser, cell_parser):
        assert printer_options(build().parse_args(["--noise-mode", "droplet"])) == {"noise_mode": "droplet"}
        assert printer_options(build().parse_args([])) == {}
    assert PrinterConfig(**printer_options(sim.build_parser().parse_args(["--noise-mode", "droplet"]))) \
        .noise_mode == "droplet"
    args = cell_parser().parse_args(["--noise-mode", "droplet", "--job-id", "job-x"])
    apply_run_defaults(args)
    printer = cell_commands(args, JobDir(tmp_path), str(tmp_path), Path(tmp_path / "s.json"), False).printer
    assert "noise_mode:=droplet" in printer
