"""`tho data check` finds the split file and the body models as the recipes do
($THO_BEHAVE_SPLIT, $THO_BODY_MODELS) and loads every gender's body model."""

from __future__ import annotations

import json
import os

import pytest
from fixtures.behave_tree import write_behave_tree, write_body_model

from tho.cli import main

TRAIN, TEST = "Date01_Sub01_boxmedium_hand", "Date03_Sub06_boxmedium_lift"


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    root = tmp_path_factory.mktemp("behave")
    write_behave_tree(root, {TRAIN: 8, TEST: 8})
    (root / "split.json").rename(root / "my_split.json")  # the recipes' default split.json is absent
    return root


@pytest.fixture
def check(monkeypatch, capsys):
    """``tho data check ROOT --dataset behave ARGS`` in this process (the CLI's own code path)."""

    def run(root, *args, env=None):
        for key in ("THO_BEHAVE_SPLIT", "THO_BODY_MODELS"):
            monkeypatch.delenv(key, raising=False)
        for key, value in (env or {}).items():
            monkeypatch.setenv(key, value)
        code = main(["data", "check", str(root), "--dataset", "behave", *args])
        out = capsys.readouterr()
        return code, out.out + out.err

    return run


def test_without_a_split_file_the_split_is_not_checked(tree, tmp_path, check):
    code, out = check(tree, env={"THO_BODY_MODELS": str(tmp_path / "none")})
    assert "split: not checked" in out and "split file not found" not in out
    # a body-model folder that was asked for and is missing makes the check fail, naming it
    assert code == 1 and f"body-model folder {tmp_path / 'none'} ($THO_BODY_MODELS) does not exist" in out, out


def test_the_split_and_body_models_come_from_the_environment(tree, tmp_path, check):
    bodies = write_body_model(tmp_path / "bodies")
    code, out = check(tree, env={"THO_BEHAVE_SPLIT": "my_split.json", "THO_BODY_MODELS": str(bodies)})
    assert code == 0, out
    assert "split file my_split.json ($THO_BEHAVE_SPLIT)" in out
    assert "body model smplh male: 60 vertices, 52 joints" in out and "body model smplh female" in out
    # a split that lists an unknown sequence is reported (it was read)
    bad = tmp_path / "bad_split.json"
    bad.write_text(json.dumps({"train": [TRAIN], "test": [TEST, "Date03_Sub07_boxmedium_gone"]}))
    code, out = check(tree, "--split", str(bad), "--body-models", str(bodies))
    assert code == 1 and "Date03_Sub07_boxmedium_gone" in out, out


def test_a_broken_or_missing_body_model_is_a_problem(tree, tmp_path, check):
    bodies = write_body_model(tmp_path / "bodies")
    (bodies / "smplh" / "SMPLH_FEMALE.npz").unlink()
    (bodies / "smplh" / "SMPLH_MALE.npz").write_bytes(b"not a model")
    code, out = check(tree, "--body-models", str(bodies))
    assert code == 1, out
    assert "PROBLEM: body model (--body-models)" in out and "SMPLH_MALE.npz" in out
    assert "no SMPLH model file for gender 'female'" in out and "mano.is.tue.mpg.de" in out
    assert os.path.isfile(bodies / "smplh" / "SMPLH_MALE.npz")  # nothing written or removed
