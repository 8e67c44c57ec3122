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
