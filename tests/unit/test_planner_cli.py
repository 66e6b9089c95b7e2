"""`rssiloc planner`'s flags: every bad one is one line and exit 2 before any session opens; the defaults."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rssiloc.services.cli import COMMANDS
from rssiloc.services.planner.__main__ import build_parser, check, main

SQUARE = [[8.0, 47.0], [8.01, 47.0], [8.01, 47.01], [8.0, 47.01], [8.0, 47.0]]


@pytest.fixture
def fence(tmp_path: Path) -> str:
    path = tmp_path / "fence.geojson"
    path.write_text(json.dumps({"type": "Polygon", "coordinates": [SQUARE]}))
    return str(path)


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    """main(argv)'s exit status (argparse's own errors exit from parse_args) and its stderr."""
    capsys.readouterr()
    try:
        code = main(argv)
    except SystemExit as exc:
        code = int(exc.code or 0)
    return code, capsys.readouterr().err


@pytest.mark.parametrize(("extra", "says"), [
    (["--airframe", "multirotor", "--advisory", "--engage"], "not allowed with"),
    (["--airframe", "multirotor", "--alt-m", "60", "--alt-max-m", "50"], "outside the band"),
    (["--airframe", "multirotor", "--alt-min-m", "45"], "outside the band"),
    (["--airframe", "multirotor", "--alt-m", "nan"], "not a finite number"),
    (["--airframe", "multirotor", "--found-radius-m", "0"], "not a finite number"),
    (["--airframe", "multirotor", "--min-command-interval-s", "0.1"], "not a finite number"),
    (["--airframe", "multirotor", "--estimate-site", "a/b"], "--estimate-site"),
    (["--airframe", "multirotor", "--vehicle", "v/1"], "--vehicle"),
    (["--airframe", "multirotor", "--vehicle", "alive"], "reserved"),
    (["--airframe", "blimp"], "invalid choice"),
    (["--airframe", "multirotor", "--after-found", "rtl"], "invalid choice"),
    ([], "--airframe"),
])
def test_bad_flags_exit_2_one_line(fence: str, extra: list[str], says: str, capsys: pytest.CaptureFixture[str]) -> None:
    code, err = run(["--vehicle", "v1", "--fence", fence, *extra], capsys)
    assert code == 2 and err.count("\n") == 1 and err.startswith("rssiloc planner: error:") and says in err, err


def test_defaults(fence: str) -> None:
    args = build_parser().parse_args(["--vehicle", "v1", "--fence", fence, "--airframe", "fixed-wing"])
    check(args)
    assert (args.engage, args.alt_m, args.found_radius_m, args.estimate_site, args.min_command_interval_s) == (
        False, 40.0, 20.0, "onboard", 2.0)
    assert args.alt_min_m is None and args.alt_max_m is None  # the band defaults to --alt-m itself
    assert args.after_found == "hand-back"  # the landed behaviour: every channel found hands back
    assert build_parser().parse_args(["--vehicle", "v1", "--fence", fence, "--airframe", "multirotor",
                                      "--after-found", "refine"]).after_found == "refine"
    assert args.fence_obj.rings_xy[0].shape == (5, 2)
    assert build_parser().parse_args(["--vehicle", "v1", "--fence", fence, "--airframe", "multirotor",
                                      "--engage"]).engage
    assert COMMANDS["planner"][0] == "rssiloc.services.planner.__main__"
