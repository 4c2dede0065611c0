"""The package is found the way `ros2 run` finds it: ament index, then `<prefix>/lib/ipc_lmi/`."""
import os
from pathlib import Path
import re
import xml.etree.ElementTree as ElementTree

from ament_index_python.packages import get_package_prefix, get_package_share_directory
from ament_index_python.resources import get_resource
import pytest

ROOT = Path(__file__).resolve().parent.parent
EXECUTABLES = ['plant', 'controller', 'gain_service', 'design', 'record', 'analyze', 'identify',
               'report', 'param']


def test_ament_index_knows_the_package() -> None:
    content, prefix = get_resource('packages', 'ipc_lmi')
    assert Path(prefix) == Path(get_package_prefix('ipc_lmi'))
    assert any(Path(p) == Path(prefix) for p in os.environ['AMENT_PREFIX_PATH'].split(':'))


@pytest.mark.parametrize('name', EXECUTABLES)
def test_executable_installed_where_ros2_run_looks(name: str) -> None:
    path = Path(get_package_prefix('ipc_lmi')) / 'lib' / 'ipc_lmi' / name
    assert path.is_file() and os.access(path, os.X_OK), path


def test_share_holds_package_xml_and_config() -> None:
    share = Path(get_package_share_directory('ipc_lmi'))
    assert (share / 'package.xml').is_file()
    assert (share / 'config' / 'physical.yaml').is_file()
    assert (share / 'config' / 'gain.yaml').is_file()


def test_package_xml_is_format_3_ament_python() -> None:
    root = ElementTree.parse(ROOT / 'package.xml').getroot()
    assert root.get('format') == '3'
    assert root.findtext('name') == 'ipc_lmi'
    assert root.find('export/build_type').text == 'ament_python'
    depends = {e.text for e in root.iter('exec_depend')}
    assert {'rclpy', 'sensor_msgs', 'std_msgs', 'std_srvs', 'diagnostic_msgs', 'geometry_msgs',
            'rosgraph_msgs', 'rcl_interfaces', 'ament_index_python'} <= depends


def test_every_ros_interface_package_imported_is_declared() -> None:
    """Each `from <pkg>.msg|srv import` in the code names a dependency of package.xml."""
    root = ElementTree.parse(ROOT / 'package.xml').getroot()
    declared = {e.text for tag in ('exec_depend', 'test_depend', 'depend')
                for e in root.iter(tag)}
    pattern = re.compile(r'^from (\w+)\.(?:msg|srv) import', re.MULTILINE)
    # rglob: the sub-packages (nodes/, plant/, ...) hold most of the imports.
    imported = {match for folder in ('ipc_lmi', 'ipc_control', 'ipc_sim', 'test', 'bench')
                for path in (ROOT / folder).rglob('*.py')
                for match in pattern.findall(path.read_text())}
    assert imported, 'no interface imports found: the pattern is wrong'
    assert imported <= declared, f'imported but not in package.xml: {imported - declared}'
