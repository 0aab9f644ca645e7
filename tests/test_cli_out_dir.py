"""`--out` that cannot be a directory (a file, or a file on its path) is a one-line error with exit
status 2 before anything runs: `hil run` (two processes and --in-process), `hil faults`, `hil
campaign`, `hil report` of a file, and `run_over_wire` itself, before any program starts."""

import pathlib

import pytest

from hil.cli import main as hil_main

ROOT = pathlib.Path(__file__).resolve().parents[1]
SEED = str(ROOT / "scenarios" / "seed_route.toml")


@pytest.fixture
def a_file(tmp_path):
    path = tmp_path / "results.txt"
    path.write_text("not a directory\n")
    return path


@pytest.mark.parametrize("argv", [
    ["run", SEED, "--out", "{out}"],
    ["run", SEED, "--in-process", "--out", "{out}"],
    ["faults", "--out", "{out}"],
    ["campaign", str(ROOT / "campaigns" / "seed_current_mc.toml"), "--out", "{out}"],
])
@pytest.mark.parametrize("under", [False, True])
def test_an_out_that_is_a_file_is_a_one_line_error(argv, under, a_file, capsys):
    out = a_file / "run" if under else a_file
    assert hil_main([arg.format(out=out) for arg in argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"hil: error: --out {out}: ")
    assert ("has a file on its path" if under else "is a file, not a directory") in err
    assert a_file.read_text() == "not a directory\n"      # left as it was


def test_hil_report_of_a_file_is_a_one_line_error(a_file, capsys):
    assert hil_main(["report", str(a_file)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a directory" in err


def test_run_over_wire_refuses_a_file_before_any_program_starts(a_file, tmp_path):
    from hil.bench.runner import run_over_wire
    from hil.wire.errors import UserError
    from hil.wire.scenario import load_scenario

    # a mode no run has: the output directory is the first thing checked
    with pytest.raises(UserError, match="is a file, not a directory"):
        run_over_wire(load_scenario(SEED), SEED, mode="no-such-mode", out_dir=a_file)
    assert list(tmp_path.iterdir()) == [a_file]           # no stderr file of a program, no manifest


def test_a_directory_that_does_not_exist_yet_is_fine(tmp_path):
    from hil.bench.outdir import check_out_dir

    assert check_out_dir(tmp_path / "new" / "run") == tmp_path / "new" / "run"
    assert not (tmp_path / "new").exists()                # checked, not made
