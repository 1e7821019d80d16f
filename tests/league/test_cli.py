from typer.testing import CliRunner

from league.cli import app


def test_demo_runs_a_round_robin_league_and_prints_its_leaderboard(league_env) -> None:
    from agents.registry import BUILTINS, shipped_bundles

    args = ["demo", "--matches-per-pair", "2", "--steps", "100", "--workers", "1"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    names = sorted(BUILTINS) + [p.name for p in shipped_bundles()]
    n = len(names) * (len(names) - 1)  # 2 per pairing
    assert f"{len(names)} agents, {n} matches" in result.output
    assert f"finished, {n}/{n} matches (0 failed)" in result.output
    for agent in names:
        assert agent in result.output
    assert (league_env / "league.db").is_file()
    assert len(list((league_env / "trajectories").rglob("*.npz"))) == n


def test_demo_rejects_bad_options_clearly(league_env) -> None:
    result = CliRunner().invoke(app, ["demo", "--steps", "-5"])
    assert result.exit_code != 0
    assert "steps must be positive" in result.output
    result = CliRunner().invoke(app, ["demo", "--workers", "0"])
    assert result.exit_code != 0
    assert "workers must be at least 1" in result.output


def test_match_plays_two_teams_and_prints_their_statistics() -> None:
    result = CliRunner().invoke(app, ["match", "random", "still", "--steps", "200", "--seed", "3"])
    assert result.exit_code == 0, result.output
    assert "200 steps" in result.output and "full time" in result.output
    for row in ("goals", "possession", "passes", "interceptions", "shots"):
        assert row in result.output


def test_match_rejects_an_unknown_team_clearly() -> None:
    result = CliRunner().invoke(app, ["match", "random", "no-such-team"])
    assert result.exit_code == 2
    assert "cannot load yellow team 'no-such-team'" in result.output


def test_agents_list_shows_builtins_and_shipped_bundles() -> None:
    result = CliRunner().invoke(app, ["agents", "list"])
    assert result.exit_code == 0, result.output
    for name in ("still", "random", "scripted", "scripted-v1"):
        assert name in result.output


def test_agents_validate_and_pack(tmp_path) -> None:
    bundle = tmp_path / "team"
    bundle.mkdir()
    (bundle / "agent.toml").write_text(
        'name = "cli-test"\nversion = "1.0.0"\nauthor = "tests"\nkind = "scripted"\n'
        '[architecture]\nteam = "random"\n'
    )
    result = CliRunner().invoke(app, ["agents", "validate", str(bundle)])
    assert result.exit_code == 0, result.output
    assert "valid" in result.output and "sha256" in result.output
    out = tmp_path / "team.zip"
    result = CliRunner().invoke(app, ["agents", "pack", str(bundle), "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert out.is_file()
    result = CliRunner().invoke(app, ["agents", "validate", str(out)])
    assert result.exit_code == 0, result.output


def test_agents_validate_reports_the_error_type(tmp_path) -> None:
    bundle = tmp_path / "bad"
    bundle.mkdir()
    (bundle / "agent.toml").write_text('name = "Bad Name"\nversion = "1"\nauthor = "x"\n')
    result = CliRunner().invoke(app, ["agents", "validate", str(bundle)])
    assert result.exit_code == 1
    assert "ManifestError" in result.output
