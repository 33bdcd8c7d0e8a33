import pytest
import yaml

from exo_pbbo.settings import PbBOConfig, load_pbbo_config
from exo_protocol.config_loader import ConfigError, build
from exo_protocol.safe_bounds import SafeBounds


def test_shipped_config_loads():
    cfg = load_pbbo_config()
    assert cfg.optimizer.sigma_n == 0.1
    assert cfg.safe_bounds.array().shape == (6, 2)


@pytest.mark.parametrize(
    "data, path, words",
    [
        ({"optimizer": {"thetta": 1}}, "optimizer.thetta", "unknown key"),
        ({"optimizer": {"theta": "abc"}}, "optimizer.theta", "expected a number"),
        ({"optimizer": {"theta": -1}}, "optimizer.theta", "> 0"),
        ({"optimizer": {"n_candidates": 1.5}}, "optimizer.n_candidates", "integer"),
        ({"optimizer": {"kernel": "matern"}}, "optimizer.kernel", "one of"),
        ({"safe_bounds": {"a1": [3, 30]}}, "safe_bounds.a2", "knots could cross"),
        ({"safe_bounds": {"b1": [5, 1]}}, "safe_bounds.b1", "low < high"),
        ({"safe_bounds": {"b1": [5]}}, "safe_bounds.b1", "2 items"),
        ({"initial_profile": [1, 5, 37, 1, 65, -9]}, "initial_profile", "a1=1"),
        ({"protocol": {"adaptive_sampling": True}}, "protocol.adaptive_sampling", "unknown key"),
    ],
)
def test_bad_values_name_the_key(data, path, words):
    with pytest.raises(ConfigError) as err:
        build(PbBOConfig, data)
    assert err.value.path == path
    assert words in str(err.value)


def test_bad_file_names_file_and_key(tmp_path):
    p = tmp_path / "pbbo.yaml"
    p.write_text(yaml.safe_dump({"optimizer": {"gamma": 2}}))
    with pytest.raises(ConfigError, match=r"pbbo.yaml: optimizer.gamma: expected a value <= 1"):
        load_pbbo_config(p)
    p.write_text("optimizer: [unclosed")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_pbbo_config(p)


def test_safe_bounds_from_array_refuses_crossing():
    arr = SafeBounds().array()
    arr[2] = [20, 48]
    with pytest.raises(ValueError, match="knots could cross"):
        SafeBounds.from_array(arr)


@pytest.mark.parametrize(
    "section, data, path",
    [
        ("control", {"cpu_latency_us": -3}, "control.cpu_latency_us"),
        ("control", {"cpu_affinity": "0"}, "control.cpu_affinity"),
        ("control", {"cpu_affinity": [0.5]}, "control.cpu_affinity"),
        ("simulation", {"realtime_transport": "udp"}, "simulation.realtime_transport"),
        ("simulation", {"motors_poll_s": 0.01}, "simulation.motors_poll_s"),
    ],
)
def test_bad_real_time_settings_name_the_key(section, data, path):
    from exo_daemon.settings import ExoConfig, load_exo_config
    from exo_protocol.config_loader import to_dict

    d = to_dict(load_exo_config())
    d[section].update(data)
    with pytest.raises(ConfigError) as err:
        build(ExoConfig, d)
    assert err.value.path.startswith(path)


def test_null_cpu_latency_makes_no_request():
    from exo_daemon.settings import ExoConfig, load_exo_config
    from exo_protocol.config_loader import to_dict

    d = to_dict(load_exo_config())
    d["control"]["cpu_latency_us"] = None
    assert build(ExoConfig, d).control.cpu_latency_us is None
