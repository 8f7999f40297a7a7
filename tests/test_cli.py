"""``fv`` as a whole, through its real entry point: quick help, one output option name, plain
numbers, and ``fv targets --csv``."""

from __future__ import annotations

import csv
import json
import re
import subprocess
import sys

import pytest
from conftest import SAMPLE_MODELS

from fv_bim.cli import SUBCOMMANDS, build_parser, main

CAPTURE = SAMPLE_MODELS / "captures" / "square_ok.npz"
SQUARE = SAMPLE_MODELS / "square_extrusion.ifc"
SQUARE_FRAME = "2wm$rOUkDVYxf97ugwTJKF"  # the assembly of square_extrusion.ifc (docs/targets.md)
HEAVY = ("numpy", "scipy", "cv2", "ifcopenshell", "shapely", "pyrealsense2")


def fv(*args: str) -> subprocess.CompletedProcess:
    """``fv`` as its own process, the way a user runs it."""
    return subprocess.run(
        [sys.executable, "-m", "fv_bim.cli", *args], capture_output=True, text=True, timeout=120
    )


def assert_one_line_error(status: int, err: str, *needles: str) -> None:
    lines = err.strip().splitlines()
    assert status == 2 and len(lines) == 1 and "Traceback" not in err, err
    assert all(needle in lines[0] for needle in needles), lines[0]


# --- start-up: help needs no library ------------------------------------------------------


@pytest.mark.parametrize("args", [["--help"], ["extract", "--help"], ["--verbose", "check", "-h"]])
def test_help_imports_no_numeric_or_ifc_library(args):
    done = subprocess.run(
        [sys.executable, "-X", "importtime", "-m", "fv_bim.cli", *args],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0 and "usage: fv" in done.stdout, done.stderr
    imported = {line.rsplit("|", 1)[-1].strip().split(".")[0] for line in done.stderr.splitlines()}
    assert imported.isdisjoint(HEAVY), sorted(imported & set(HEAVY))


def test_help_lists_every_subcommand_and_each_has_its_own_help(capsys):
    with pytest.raises(SystemExit) as done:
        main(["--help"])
    listing = capsys.readouterr().out
    assert done.value.code == 0
    for name in SUBCOMMANDS:
        assert re.search(rf"^    {name} +\S", listing, flags=re.M), name
        with pytest.raises(SystemExit) as done:
            main([name, "--help"])
        assert done.value.code == 0 and f"usage: fv {name}" in capsys.readouterr().out


def test_an_unknown_subcommand_is_refused_with_the_list():
    done = fv("chek")
    assert done.returncode == 2 and "invalid choice: 'chek'" in done.stderr
    assert "'check'" in done.stderr and "Traceback" not in done.stderr


# --- one output option: -o/--out ---------------------------------------------------------


@pytest.mark.parametrize(
    ("command", "rest"),
    [
        ("capture", []),
        ("check", ["m.ifc", "c.npz", "--obs", "o.csv", "--element", "G"]),
        ("simulate", ["m.ifc", "--element", "G", "--camera", "pose.json"]),
        ("demo", []),
    ],
)
def test_main_output_is_o_or_out_everywhere(command, rest, capsys):
    for spelling in ("-o", "--out"):
        argv = [command, *rest, spelling, "result"]
        assert build_parser(argv).parse_args(argv).out == "result"
    with pytest.raises(SystemExit):
        main([command, "--help"])
    listing = capsys.readouterr().out
    assert re.search(r"^  -o (\S+), --out \1( |$)", listing, flags=re.M), listing
    assert "--output" not in listing


def test_capture_still_takes_output_but_not_beside_out(tmp_path, capsys):
    assert main(["capture", "--output", str(tmp_path / "x.png")]) == 2
    assert "expected .npz or .db3" in capsys.readouterr().err
    with pytest.raises(SystemExit) as done:
        main(["capture", "-o", "a.npz", "--output", "b.npz"])
    assert done.value.code == 2 and "not allowed with argument -o/--out" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_an_output_is_required_where_there_is_no_default(capsys):
    with pytest.raises(SystemExit) as done:
        main(["capture"])
    assert done.value.code == 2 and "-o/--out" in capsys.readouterr().err
    argv = ["demo"]
    assert build_parser(argv).parse_args(argv).out == "fv-demo"


# --- numbers are plain decimals ----------------------------------------------------------


@pytest.mark.parametrize("seed", ["1_0,5", "10,5_0", "١٠,5", "0x10,5", "1.5,2", "10", "10,5,1"])
def test_a_seed_that_is_no_two_plain_integers_is_refused(seed, capsys):
    status = main(["extract", str(CAPTURE), "--seed", seed])
    assert_one_line_error(status, capsys.readouterr().err, "--seed", "U,V", "424,120")


def test_check_refuses_such_a_seed_too(tmp_path, capsys):
    out = tmp_path / "o.ifc"
    obs = SAMPLE_MODELS / "captures" / "square_ok.obs.csv"
    argv = ["check", str(SQUARE), str(CAPTURE), "--obs", str(obs), "--seed", "1_0,5"]
    assert_one_line_error(main([*argv, "--out", str(out)]), capsys.readouterr().err, "--seed")
    assert not out.exists()


def test_toward_and_lengths_are_plain_numbers_too(capsys):
    status = main(["targets", str(SQUARE), "--element", SQUARE_FRAME, "--toward", "1_0,0,0"])
    assert_one_line_error(status, capsys.readouterr().err, "--toward", "X,Y,Z")
    with pytest.raises(SystemExit) as done:
        main(["targets", str(SQUARE), "--element", SQUARE_FRAME, "--spacing", "1_5"])
    err = capsys.readouterr().err
    assert done.value.code == 2 and "--spacing expects a length in metres" in err


# --- fv targets --csv --------------------------------------------------------------------


def test_targets_csv_holds_the_positions_the_json_has(tmp_path):
    args = ["targets", str(SQUARE), "--element", SQUARE_FRAME, "--spacing", "0.3"]
    as_csv, as_json = tmp_path / "t.csv", tmp_path / "t.json"
    by_csv, by_json = fv(*args, "--csv", str(as_csv)), fv(*args, "--json", str(as_json))
    assert by_csv.returncode == 0 and by_json.returncode == 0, by_csv.stderr + by_json.stderr
    assert by_csv.stdout == by_json.stdout  # the same table printed either way
    with as_csv.open(newline="") as f:
        rows = list(csv.DictReader(f))
    payload = json.loads(as_json.read_text())
    assert list(rows[0]) == ["element", "member", "name", "face", "index", "x", "y", "z"] + [
        f"{v}_{c}" for v in ("approach", "axis") for c in "xyz"
    ] + ["source"]
    assert len(rows) == len(payload["points"]) == 14
    for row, point in zip(rows, payload["points"], strict=True):
        assert row["element"] == SQUARE_FRAME
        assert (row["member"], row["name"], int(row["index"])) == (
            point["member"],
            point["name"] or "",
            point["index"],
        )
        assert [float(row[c]) for c in "xyz"] == point["xyz"]  # written to round-trip


def test_targets_writes_csv_or_json_not_both(tmp_path):
    done = fv(
        "targets",
        str(SQUARE),
        "--element",
        SQUARE_FRAME,
        "--csv",
        str(tmp_path / "t.csv"),
        "--json",
        str(tmp_path / "t.json"),
    )
    assert done.returncode == 2 and "not allowed with argument --csv" in done.stderr
    assert not list(tmp_path.iterdir())


def test_targets_csv_over_the_model_is_refused(capsys):
    status = main(["targets", str(SQUARE), "--element", SQUARE_FRAME, "--csv", str(SQUARE)])
    assert_one_line_error(status, capsys.readouterr().err, "overwrite an input")
