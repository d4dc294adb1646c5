import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))  # the tests' own helper modules

import pytest
from wheel_install import Installed, build_and_install


@pytest.fixture(scope="session")
def installed_wheel(tmp_path_factory) -> Installed:
    """The wheel, built once per run and installed into a fresh virtual environment."""
    return build_and_install(tmp_path_factory.mktemp("wheel"))
