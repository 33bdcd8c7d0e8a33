import pytest

from tests.helpers import RunningDaemon, free_port


@pytest.fixture
def endpoint():
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture
def daemon(endpoint, tmp_path):
    table = tmp_path / "profiles.yaml"
    with RunningDaemon(endpoint, table) as d:
        yield d
