import pytest

from synergait import cli, paths


def test_help_lists_registered_commands(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "synergait" in out


def test_no_command_prints_help_and_exits_2(capsys):
    assert cli.main([]) == 2
    assert "usage" in capsys.readouterr().out


def test_resolve_clip_by_name_and_path(tmp_path):
    walk = paths.resolve_clip("walk")
    assert walk.name == "walk.txt" and walk.is_file()
    own = tmp_path / "mine.txt"
    own.write_text("{}")
    assert paths.resolve_clip(own) == own


def test_resolve_clip_unknown_names_the_clip_and_lists_shipped():
    with pytest.raises(FileNotFoundError, match=r"'no_such_clip'.*shipped: .*walk"):
        paths.resolve_clip("no_such_clip")


def test_shipped_clips_and_provenance_are_installed():
    names = sorted(p.stem for p in paths.MOCAP_DIR.glob("*.txt"))
    assert names == ["jump", "kick", "punch", "turn_left0", "turn_left1", "turn_right0", "turn_right1",
                     "walk", "walk_forward"]
    assert (paths.MOCAP_DIR / "PROVENANCE.md").is_file()
