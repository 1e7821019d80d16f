"""`vsss experiment paper`: bad input is a clear error (exit 2) before anything is played."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from cli import app


@pytest.mark.parametrize(
    ("args", "message"),
    [(["--matches", "3"], "--matches must be an even number"),
     (["--variation", "wild"], "unknown variation profile"),
     (["--phrl", "a,b", "--matd3", "c"], "as many of one as of the other: got 2 and 1"),
     (["--phrl", " , ", "--matd3", ","], "got 0 and 0"),
     (["--phrl", "nowhere-p", "--matd3", "nowhere-m"], "missing bundle(s): nowhere-p")],
)  # fmt: skip
def test_paper_refuses_bad_options(tmp_path, args, message):
    out = tmp_path / "results.md"
    result = CliRunner().invoke(app, ["experiment", "paper", "--out", str(out), *args])
    assert result.exit_code == 2, result.output
    assert message in " ".join(result.output.split())
    assert not out.exists()
