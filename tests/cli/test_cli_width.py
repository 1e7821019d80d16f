"""The terminal at 80 columns: boards, reports, the agent list and every --help fit whole
(no line over 80, no cell cut to `…`); --wide adds the KPIs, printed whole."""

from __future__ import annotations

import pytest
import typer
from typer.testing import CliRunner

from cli import app

WIDTH = 80
AT_80 = {"COLUMNS": str(WIDTH), "LINES": "40"}
# names as long as the shipped bundles' (phrl-nn-v1@1.0.0, scripted-v1@1.0.0)
LONG_NAMES = ("scripted-v1", "phrl-nn-alt", "maddpg-v3x", "matd3-v3x", "phrl-rn-alt", "tiny-v1")


def vsss(*args: str):
    return CliRunner().invoke(app, list(args), env=AT_80, terminal_width=WIDTH)


def assert_fits(output: str) -> None:
    long = [line for line in output.splitlines() if len(line) > WIDTH]
    assert not long, "\n".join(long)
    assert "\u2026" not in output, output  # rich's ellipsis: a cell cut short


def scripted_bundle(folder, name: str) -> str:
    folder.mkdir()
    (folder / "agent.toml").write_text(
        f'name = "{name}"\nversion = "1.0.0"\nauthor = "tests"\nkind = "scripted"\n'
        'description = "a scripted test team"\n[architecture]\nteam = "random"\n'
    )
    return str(folder)


@pytest.fixture(scope="module")
def ten_agents(tmp_path_factory):
    """A finished round robin of ten agents (the demo's count), six with long names."""
    from league.settings import get_settings

    root = tmp_path_factory.mktemp("width")
    mp = pytest.MonkeyPatch()
    mp.setenv("VSSS_DATA_DIR", str(root / "data"))
    mp.delenv("VSSS_DATABASE_URL", raising=False)
    get_settings.cache_clear()
    refs = ["chase", "random", "scripted", "still"]
    refs += [scripted_bundle(root / name, name) for name in LONG_NAMES]
    created = vsss(
        "tournament", "create", "--agents", ",".join(refs), "--matches-per-pair", "1",
        "--steps", "40", "--seed", "5",
    )  # fmt: skip
    assert created.exit_code == 0, created.output
    ran = vsss("tournament", "run", "1", "--workers", "1", "--batch-size", "15")
    assert ran.exit_code == 0, ran.output
    yield ran
    mp.undo()
    get_settings.cache_clear()


@pytest.mark.slow
def test_the_default_board_fits_80_columns_whole(ten_agents) -> None:
    for output in (ten_agents.output, vsss("leaderboard").output):
        assert_fits(output)
        header = next(line for line in output.splitlines() if "W/D/L" in line)
        assert header.split() == ["#", "agent", "Elo", "[95", "%", "CI]", "W/D/L", "points"]
        for name in LONG_NAMES:
            assert f" {name}@1.0.0 " in output  # whole, never cut
    row = next(line for line in output.splitlines() if " scripted-v1@1.0.0 " in line)
    rank, _, elo, low, high, wdl, points = row.split()
    wins, draws, losses = map(int, wdl.split("/"))
    assert wins + draws + losses == 9 and float(points) == wins + draws / 2
    assert low.startswith("[") and high.endswith("]") and rank.isdigit()


@pytest.mark.slow
def test_wide_adds_the_kpis_printed_whole(ten_agents) -> None:
    result = vsss("leaderboard", "--wide")
    assert result.exit_code == 0, result.output
    assert "\u2026" not in result.output
    header = next(line for line in result.output.splitlines() if "W/D/L" in line)
    for column in ("points", "score", "GF:GA", "poss.", "passes", "int."):
        assert column in header


@pytest.mark.slow
def test_the_tournament_report_fits_80_columns(ten_agents) -> None:
    result = vsss("report", "tournament", "1")
    assert result.exit_code == 0, result.output
    assert_fits(result.output)
    assert "mean points, row vs column" in result.output
    header = next(
        line for line in result.output.splitlines() if line.split()[:3] == ["1", "2", "3"]
    )
    assert header.split() == [str(i) for i in range(1, 11)]  # columns by rank
    wide = vsss("report", "tournament", "1", "--wide")
    assert wide.exit_code == 0 and "\u2026" not in wide.output
    assert "distinct games per pairing" in wide.output


def test_agents_list_fits_80_columns_without_cutting_the_path() -> None:
    from agents.registry import BUILTINS, shipped_bundles

    result = vsss("agents", "list")
    assert result.exit_code == 0, result.output
    assert_fits(result.output)
    rows = [line.split()[:2] for line in result.output.splitlines() if line.strip()]
    for name in BUILTINS:
        assert [name, "built-in"] in rows
    folder = shipped_bundles()[0].parent
    assert f"shipped bundles: {folder}/NAME" in result.output.replace("\n", "")
    # a description wraps onto a few lines, not eight
    assert len(result.output.splitlines()) <= 3 * (len(BUILTINS) + len(shipped_bundles())) + 5
    wide = vsss("agents", "list", "--wide")
    for path in shipped_bundles():
        assert str(path) in wide.output


def commands(group, path=()):
    yield list(path)
    for name, sub in getattr(group, "commands", {}).items():
        yield from commands(sub, (*path, name))


@pytest.mark.parametrize("path", list(commands(typer.main.get_command(app))), ids=" ".join)
def test_every_help_reads_as_paragraphs_at_80_columns(path) -> None:
    result = vsss(*path, "--help")
    assert result.exit_code == 0, result.output
    assert_fits(result.output)
    # the text above the options: a line ends a sentence, or the next one fills the width
    text = result.output.split("\u256d")[0].splitlines()
    for line, after in zip(text, text[1:], strict=False):
        words = after.split()
        if line.strip() and words and not line.startswith(" Usage"):
            assert len(line.rstrip()) + 1 + len(words[0]) > WIDTH - 2, (line, after)
