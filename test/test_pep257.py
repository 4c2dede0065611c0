"""ament's pep257 docstring rules over the package code."""
from pathlib import Path

from ament_pep257.main import main
import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(ROOT)
    rc = main(argv=['ipc_lmi', 'ipc_control', 'ipc_sim', 'test', 'bench'])
    assert rc == 0, 'Found code style errors / warnings'
