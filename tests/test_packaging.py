import subprocess
import sys
from pathlib import Path

import pytest

import dtpolicy

ROOT = Path(__file__).resolve().parents[1]


def test_every_subpackage_is_packaged():
    tomllib = pytest.importorskip("tomllib")
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(config["packages"])
    found = {".".join(p.relative_to(ROOT).parent.parts) for p in (ROOT / "dtpolicy").rglob("__init__.py")}
    assert found <= listed, f"add {sorted(found - listed)} to [tool.setuptools] packages in pyproject.toml"
    assert config["package-dir"]["dtpolicy.zoo"] == "zoo"


def test_public_api_and_lazy_import():
    for name in dtpolicy.__all__:
        assert getattr(dtpolicy, name) is not None
    code = "import sys, dtpolicy.envs; print('torch' in sys.modules, 'transformers' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False"]
