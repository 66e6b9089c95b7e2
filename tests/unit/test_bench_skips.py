"""A benchmark whose data is absent says "skipped:" and exits bench.SKIPPED, which a script tells from success."""

from __future__ import annotations

from pathlib import Path

import pytest

from bench import SKIPPED, bench_aerpaw, bench_afar_environment


@pytest.mark.parametrize("bench", [bench_aerpaw, bench_afar_environment])
def test_absent_data_is_a_skip_not_a_success(bench: object, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = bench.main(["--data", str(tmp_path / "absent")])  # type: ignore[attr-defined]
    assert code == SKIPPED != 0
    assert capsys.readouterr().out.startswith("skipped: ")
