"""The README's commands, run from the repository root as written, write only ignored paths."""
from __future__ import annotations

from pathlib import Path
import re
import shlex
import subprocess

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / 'README.md'
# Targets that exist to rewrite committed files, each named for what it rewrites (README).
MAINTAINER_TARGETS = {'docs', 'docs-demo', 'bench', 'reliability', 'gains'}
# Targets whose output goes to ignored folders (.venv, build, install, log, runs/).
USER_TARGETS = {'demo', 'test', 'build', 'setup', 'lint', 'report', 'clean'}
# What an executable writes when no output is named (its own default, relative to the cwd).
DEFAULT_OUTPUTS = {'design': 'runs/gain.yaml'}
OUTPUT_OPTIONS = ('--output', '-o', '--out')


def readme_commands(text: str) -> list[str]:
    """Return every command of the README: bash blocks' lines and inline ``ros2 run`` spans."""
    # Inline spans without [optional] parts are commands a reader copies as they stand.
    commands = re.findall(r'`(ros2 run ipc_lmi [^`\[]+)`', text)
    for block in re.findall(r'```bash\n(.*?)```', text, flags=re.S):
        for line in block.splitlines():
            code = line.split('  #')[0].split(' # ')[0].strip()
            if code and not code.startswith('#'):
                commands.append(code)
    return commands


def written_paths(command: str) -> list[str]:
    """Return the paths ``command`` writes (relative to the repository root); raise if unsure."""
    words = shlex.split(command.replace('>', ' > '))
    paths = [words[i + 1] for i, word in enumerate(words[:-1]) if word == '>']
    words = words[:words.index('>')] if '>' in words else words
    named = [words[i + 1] for i, word in enumerate(words[:-1]) if word in OUTPUT_OPTIONS]
    paths += named
    if words[:3] == ['ros2', 'run', 'ipc_lmi'] and len(words) > 3:
        executable = words[3]
        if executable == 'record' and not named and 'recover' not in words:
            raise AssertionError(f'{command!r}: record without --output writes rosbag2_<time> '
                                 'in the current folder')
        if executable == 'analyze' and not named:
            bag = next(word for word in words[4:] if not word.startswith('-'))
            paths.append(f'{bag.rstrip("/")}_analysis')
        if executable in DEFAULT_OUTPUTS and not named:
            paths.append(DEFAULT_OUTPUTS[executable])
    return paths


def is_ignored(path: str) -> bool:
    probe = (ROOT / path / 'probe') if not Path(path).suffix else ROOT / path
    done = subprocess.run(['git', 'check-ignore', '-q', '--no-index', str(probe)], cwd=ROOT,
                          check=False)
    return done.returncode == 0


def test_every_output_of_a_readme_command_is_ignored() -> None:
    commands = readme_commands(README.read_text())
    assert len(commands) > 20, 'the README lost its command blocks'
    outputs = {command: written_paths(command) for command in commands}
    assert any(outputs.values()), 'no README command writes anything: the parser is broken'
    tracked = {command: [path for path in paths if not is_ignored(path)]
               for command, paths in outputs.items()}
    assert not any(tracked.values()), {c: p for c, p in tracked.items() if p}


def test_readme_make_targets_are_known() -> None:
    """A make target in the README writes ignored folders or is a maintainer target."""
    text = README.read_text()
    targets = set(re.findall(r'`make ([a-z-]+)`', text))
    assert {'demo', 'test'} <= targets
    assert targets <= USER_TARGETS | MAINTAINER_TARGETS, targets - USER_TARGETS
    makefile = (ROOT / 'Makefile').read_text()
    for target in targets:
        assert re.search(rf'^{re.escape(target)}:', makefile, flags=re.M), target


@pytest.mark.parametrize('command, paths', [
    ('ros2 run ipc_lmi record --output run1', ['run1']),
    ('ros2 param dump /gain_service > gs.yaml', ['gs.yaml']),
    ('ros2 run ipc_lmi analyze run1', ['run1_analysis']),
    ('ros2 run ipc_lmi design --config config/design_spec.yaml --output config/gain_spec.yaml',
     ['config/gain_spec.yaml']),
])
def test_the_check_catches_what_the_issue_saw(command: str, paths: list[str]) -> None:
    """The commands that left files in the tree (issue 19) are caught by the check."""
    assert written_paths(command) == paths
    assert not any(is_ignored(path) for path in paths)


def test_record_without_output_is_caught() -> None:
    with pytest.raises(AssertionError, match='rosbag2_'):
        written_paths('ros2 run ipc_lmi record')
