"""Every file, module and executable that README.md and docs/*.md name exists."""
from __future__ import annotations

from pathlib import Path
import re
import subprocess

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCUMENTS = [ROOT / 'README.md', *sorted((ROOT / 'docs').glob('*.md'))]
FILE_NAME = re.compile(r'`([A-Za-z0-9_.$/<>-]+\.(?:py|md|yaml|xml|json|png|gif|urdf|txt|cfg|ini|'
                       r'sh|mcap|db3))`')
MODULE_NAME = re.compile(r'`((?:ipc_control|ipc_sim|ipc_lmi|bench)(?:\.[a-z_0-9]+)+)`')
EXECUTABLE = re.compile(r'ros2 run ipc_lmi ([a-z_]+)')
# Names the tools write into a run's folder or a bag (not files of this repository): each must
# be a name the code writes, which test_generated_names_are_written_by_the_code checks.
GENERATED = {'report.md', 'report.json', 'response.png', 'timing.png', 'run.gif',
             'fingerprint.json', 'metadata.yaml', 'reproduction.json', 'gain.yaml'}
# The README's example names for files a user creates (under the ignored runs/).
USER_PATHS = ('runs/',)
# Files inside an example bag that docs/recording.md describes (a split bag, a Jazzy bag).
BAG_EXAMPLES = {'name_0.mcap', 'name_1.mcap', 'run/metadata.yaml', 'run/run_0.mcap'}
# A markdown document cited anywhere in the text, with or without backticks or a link.
DOCUMENT_NAME = re.compile(r'(?<![\w/.-])([A-Za-z0-9_-]+(?:/[A-Za-z0-9_-]+)*\.md)\b')


def _tracked() -> list[str]:
    done = subprocess.run(['git', 'ls-files'], cwd=ROOT, capture_output=True, text=True,
                          check=True)
    return done.stdout.split()


def _named(pattern: re.Pattern[str]) -> dict[str, set[str]]:
    """Return each name the documents match, with the documents that name it."""
    names: dict[str, set[str]] = {}
    for document in DOCUMENTS:
        for name in pattern.findall(document.read_text()):
            names.setdefault(name, set()).add(document.name)
    return names


def _exists(name: str, tracked: list[str]) -> bool:
    if '<' in name or '$' in name or name.startswith(USER_PATHS):
        return True  # a pattern (<bag>_analysis/...) or a user's own path
    if '/' in name:
        return (ROOT / name).exists() or any(path.endswith('/' + name) for path in tracked)
    return any(Path(path).name == name for path in tracked)


def test_every_named_file_exists() -> None:
    tracked = _tracked()
    missing = {name: sorted(docs) for name, docs in _named(FILE_NAME).items()
               if name not in GENERATED | BAG_EXAMPLES and not _exists(name, tracked)}
    assert not missing, f'named in the docs but not in the repository: {missing}'


def test_every_cited_document_is_in_a_clone() -> None:
    """A document cited by name (design.md, maths.md) is one a clone has, not a shared note."""
    tracked = _tracked()
    missing = {name: sorted(docs) for name, docs in _named(DOCUMENT_NAME).items()
               if name not in GENERATED and not _exists(name, tracked)}
    assert not missing, f'documents cited that a clone does not have: {missing}'


def test_every_named_module_exists() -> None:
    missing = {}
    for name, docs in _named(MODULE_NAME).items():
        path = ROOT / name.replace('.', '/')
        if not (path.with_suffix('.py').is_file() or (path / '__init__.py').is_file()):
            missing[name] = sorted(docs)
    assert not missing, f'modules named in the docs that do not exist: {missing}'


def test_every_named_executable_is_installed() -> None:
    setup = (ROOT / 'setup.py').read_text()
    executables = set(re.findall(r"'([a-z_]+) = ", setup))
    assert {'plant', 'controller', 'gain_service', 'design', 'record', 'analyze'} <= executables
    missing = {name: sorted(docs) for name, docs in _named(EXECUTABLE).items()
               if name not in executables and name != 'EXE'}
    assert not missing, f'executables named in the docs that setup.py does not install: {missing}'


def test_generated_names_are_written_by_the_code() -> None:
    code = '\n'.join(path.read_text() for package in ('ipc_control', 'ipc_sim', 'ipc_lmi')
                     for path in (ROOT / package).rglob('*.py'))
    unwritten = sorted(name for name in GENERATED if f"'{name}'" not in code
                       and f'"{name}"' not in code)
    assert not unwritten, f'names the docs call generated that no code writes: {unwritten}'


@pytest.mark.parametrize('name', ['loop_stats.py', 'ipc_control.loop.periodic_loop',
                                  'design.md'])
def test_the_check_catches_a_name_that_does_not_exist(name: str) -> None:
    tracked = _tracked()
    if name.endswith('.py') or name.endswith('.md'):
        assert not _exists(name, tracked)
    else:
        assert not (ROOT / name.replace('.', '/')).with_suffix('.py').is_file()
