"""`synergait play` end to end (short headless runs)."""

import json

from synergait import cli


def test_play_servo_biped_twin_walks_with_the_synergy_cpg(capsys):
    assert cli.main(["play", "--robot", "servo_biped", "--physics", "--seconds", "4", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["robot"] == "servo_biped" and out["reference"] == "cpg"
    assert out["fell"] is False and out["seconds"] == 4.0
    assert out["distance_m"] > 0.4  # about 0.17 m/s once walking


def test_play_humanoid_walks_on_the_live_cpg_by_default(capsys):
    assert cli.main(["play", "--physics", "--seconds", "3", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["reference"] == "cpg" and out["fell"] is False
    assert out["distance_m"] > 1.8


def test_play_humanoid_on_the_clip_spline(capsys):
    assert cli.main(["play", "--physics", "--reference", "clip", "--seconds", "3", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["reference"] == "clip" and out["fell"] is False
    assert out["distance_m"] > 1.8


def test_play_biped_rejects_the_clip_reference(capsys):
    assert cli.main(["play", "--robot", "servo_biped", "--physics", "--reference", "clip", "--seconds", "1"]) == 2
    assert "--reference clip is for the humanoid" in capsys.readouterr().err


def test_play_kinematic_propagates_the_cpg_walk_without_skating(capsys):
    assert cli.main(["play", "--kinematic", "--seconds", "8", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["mode"] == "kinematic" and out["style"] == "walk"
    assert out["speed_error"] < 0.1  # propagation speed within 10 % of the clip's 0.978 m/s
    assert out["foot_skate_mean_mps"] < 0.1
    assert 5.0 < out["distance_m"] < 10.0


def test_play_rejects_physics_and_kinematic_together(capsys):
    assert cli.main(["play", "--physics", "--kinematic"]) == 2
    assert "not both" in capsys.readouterr().err
