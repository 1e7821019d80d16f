from typer.testing import CliRunner

from cli import app

WIDE = {"COLUMNS": "200"}  # rich wraps at the terminal's width: keep each row on one line


def table_rows(output: str) -> dict[str, list[str]]:
    """A rich table's body rows, by their first cell: {first: [the other cells]}."""
    rows = {}
    for line in output.splitlines():
        if line.startswith("\u2502"):  # a body row: │ cell │ cell │
            cells = [c.strip() for c in line.split("\u2502")[1:-1]]
            rows[cells[0]] = cells[1:]
    return rows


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


def test_match_prints_the_score_and_the_statistics_the_match_produced() -> None:
    from agents.play import play_match, team_summary
    from agents.registry import make_team
    from arena.config import ArenaConfig, Mode

    result = CliRunner().invoke(
        app, ["match", "scripted", "random", "--steps", "300", "--seed", "3"], env=WIDE
    )
    assert result.exit_code == 0, result.output
    cfg = ArenaConfig(mode=Mode.MATCH, match_steps=300)
    report = play_match(make_team("scripted"), make_team("random"), cfg=cfg, seed=3)
    expected = team_summary(report)
    lines = result.output.splitlines()
    assert lines[0].startswith(
        f"scripted {report.score[0]} - {report.score[1]} random  (match, seed 3, 300 steps, "
        "full time"
    )
    rows = table_rows(result.output)
    for key in ("goals", "passes", "interceptions", "shots", "touches", "faults"):
        blue, yellow = (str(int(expected[side][key])) for side in ("blue", "yellow"))
        assert rows[key] == [blue, yellow], key
    blue, yellow = (f"{expected[side]['possession']:.0%}" for side in ("blue", "yellow"))
    assert rows["possession"] == [blue, yellow]


def test_match_rejects_an_unknown_team_clearly() -> None:
    result = CliRunner().invoke(app, ["match", "random", "no-such-team"])
    assert result.exit_code == 2
    assert "cannot load yellow team 'no-such-team'" in result.output


def test_agents_list_shows_each_builtin_and_shipped_bundle_with_its_kind() -> None:
    from agents.bundle import load_bundle
    from agents.registry import BUILTINS, shipped_bundles

    result = CliRunner().invoke(app, ["agents", "list", "--wide"], env=WIDE)
    assert result.exit_code == 0, result.output
    # --wide prints every row whole on one line: name, kind, source (bundles), description
    lines = [line for line in result.output.splitlines()[3:] if line.strip()]
    rows = {line.split()[0]: line.split(None, 1)[1].rstrip() for line in lines}
    for name, (_, description) in BUILTINS.items():
        assert rows[name].split(None, 1) == ["built-in", description]
    for path in shipped_bundles():
        manifest = load_bundle(path).manifest
        kind, source, description = rows[manifest.name].split(None, 2)
        assert (kind, source, description) == (manifest.kind, str(path), manifest.description)


def test_agents_validate_and_pack(tmp_path) -> None:
    from agents.bundle import validate_bundle

    bundle = tmp_path / "team"
    bundle.mkdir()
    (bundle / "agent.toml").write_text(
        'name = "cli-test"\nversion = "1.0.0"\nauthor = "tests"\nkind = "scripted"\n'
        '[architecture]\nteam = "random"\n'
    )
    sha256 = validate_bundle(bundle).sha256
    result = CliRunner().invoke(app, ["agents", "validate", str(bundle)], env=WIDE)
    assert result.exit_code == 0, result.output
    assert result.output.splitlines() == [
        "valid cli-test 1.0.0 (scripted) by tests",
        f"sha256 {sha256}",
    ]
    out = tmp_path / "team.zip"
    result = CliRunner().invoke(app, ["agents", "pack", str(bundle), "-o", str(out)], env=WIDE)
    assert result.exit_code == 0, result.output
    packed = validate_bundle(out)
    assert result.output.splitlines() == [
        f"packed cli-test 1.0.0 -> {out}",
        f"sha256 {packed.sha256}",
    ]
    result = CliRunner().invoke(app, ["agents", "validate", str(out)], env=WIDE)
    assert result.exit_code == 0, result.output
    assert result.output.splitlines()[0] == "valid cli-test 1.0.0 (scripted) by tests"


def test_agents_validate_reports_the_error_type(tmp_path) -> None:
    bundle = tmp_path / "bad"
    bundle.mkdir()
    (bundle / "agent.toml").write_text('name = "Bad Name"\nversion = "1"\nauthor = "x"\n')
    result = CliRunner().invoke(app, ["agents", "validate", str(bundle)], env=WIDE)
    assert result.exit_code == 1
    assert result.output.startswith("invalid (ManifestError): ")
