import subprocess
import sys

from test_persistence import trained

from dtpolicy.cli import main
from dtpolicy.hub import ZOO_PATH_ENV


def test_list_and_info(tmp_path, monkeypatch, capsys):
    trained().save_pretrained(tmp_path / "zoo" / "toy")
    monkeypatch.setenv(ZOO_PATH_ENV, str(tmp_path / "zoo"))
    assert main(["list"]) == 0
    assert "toy" in capsys.readouterr().out
    assert main(["info", "toy"]) == 0
    assert '"obs_dim": 3' in capsys.readouterr().out
    assert main(["info", "nope"]) == 2
    err = capsys.readouterr().err
    assert "available zoo names: [" in err and "'toy'" in err


def test_console_script_runs():
    out = subprocess.run([sys.executable, "-m", "dtpolicy.cli", "--help"], capture_output=True, text=True, check=True)
    assert "list" in out.stdout and "info" in out.stdout


def test_train_finds_the_recipe_of_every_zoo_entry(monkeypatch, capsys):
    import dtpolicy.recipes as recipes

    seen = []
    monkeypatch.setattr(recipes, "train_shared_recipe", lambda recipe, out, **kw: seen.append(recipe) or {})
    monkeypatch.setattr(recipes, "train_recipe", lambda recipe, *a, **kw: seen.append(recipe) or (None, 0.0))
    for name in ("he1", "ac4", "cm3-lqg", "backbone", "he1-shared"):
        assert main(["train", name, "--out", "unused"]) == 0
    kinds = [(type(r).__name__, r.name) for r in seen]
    assert kinds == [("Recipe", "he1"), ("Recipe", "ac4"), ("Recipe", "cm3-lqg"), ("SharedRecipe", "backbone"),
                     ("SharedRecipe", "backbone")]  # an adapter is trained by its backbone's recipe
    assert seen[1].model["action_inputs"] is False and seen[2].behaviour == "lqg"
