from typer.testing import CliRunner

from league.cli import app


def test_demo_plays_a_match_and_prints_score_and_events() -> None:
    result = CliRunner().invoke(app, ["demo", "--steps", "300", "--seed", "2"])
    assert result.exit_code == 0, result.output
    assert "300 steps" in result.output
    assert "score" in result.output
    assert "kickoff" in result.output  # the match starts with one


def test_demo_rejects_bad_options_clearly() -> None:
    result = CliRunner().invoke(app, ["demo", "--steps", "-5"])
    assert result.exit_code != 0
    assert "steps must be positive" in result.output
    result = CliRunner().invoke(app, ["demo", "--mode", "basketball"])
    assert result.exit_code != 0
    assert "basketball" in result.output
