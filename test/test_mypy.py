"""mypy over the packages, with the strictness and the per-module ignores of setup.cfg [mypy]."""
from pathlib import Path

from mypy import api
import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.mypy
@pytest.mark.linter
def test_mypy(monkeypatch: pytest.MonkeyPatch) -> None:
    # In-process (mypy.api), from the repository root: setup.cfg names the files and options.
    monkeypatch.chdir(ROOT)
    stdout, stderr, status = api.run(['--config-file', str(ROOT / 'setup.cfg')])
    assert status == 0, f'mypy found type errors (setup.cfg [mypy]):\n{stdout}{stderr}'
