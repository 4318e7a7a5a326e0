"""Config precedence (defaults < preset < params file < --set) and one-line refusals."""

import pytest

from e2eplan.config import Params, describe, field_docs, load_params, to_dict
from e2eplan.errors import ConfigError


def test_defaults_without_params_file(tmp_path):
    p = load_params(cwd=tmp_path)
    assert p == Params()
    assert p.common.pieces == 4 and p.common.lam == 5
    assert p.common.limits.v_max == 4.0


def test_precedence_preset_params_set(tmp_path):
    params = tmp_path / "p.yaml"
    params.write_text("gen_worlds:\n  count: 7\n  width: 40.0\n")
    p = load_params(preset="tiny", cwd=tmp_path)
    assert p.gen_worlds.count == 3  # preset over defaults
    assert p.gen_worlds.width == 30.0
    p = load_params(preset="tiny", params_file=params, cwd=tmp_path)
    assert p.gen_worlds.count == 7  # params file over preset, key by key
    assert p.gen_worlds.width == 40.0
    assert p.gen_worlds.length == 30.0  # untouched preset key survives
    p = load_params(preset="tiny", params_file=params, overrides=["gen_worlds.count=9"], cwd=tmp_path)
    assert p.gen_worlds.count == 9  # --set over everything


def test_local_params_yaml_used_only_without_preset(tmp_path):
    (tmp_path / "params.yaml").write_text("gen_worlds:\n  count: 5\n")
    assert load_params(cwd=tmp_path).gen_worlds.count == 5
    assert load_params(preset="tiny", cwd=tmp_path).gen_worlds.count == 3


def test_nested_set_and_dotted_keys(tmp_path):
    p = load_params(overrides=["common.limits.v_max=5.5", "common.camera.width=64"], cwd=tmp_path)
    assert p.common.limits.v_max == 5.5
    assert p.common.camera.width == 64
    f = tmp_path / "p.yaml"
    f.write_text("common:\n  limits.a_max: 6\n")
    assert load_params(params_file=f, cwd=tmp_path).common.limits.a_max == 6.0


@pytest.mark.parametrize(
    "override, key",
    [
        ("gen_worlds.cout=3", "gen_worlds.cout"),
        ("gen_wrlds.count=3", "gen_wrlds"),
        ("gen_worlds.count=abc", "gen_worlds.count"),
        ("gen_worlds.count=2.5", "gen_worlds.count"),
        ("gen_worlds.width=-1", "gen_worlds.width"),
        ("gen_worlds.val_fraction=1.5", "gen_worlds.val_fraction"),
        ("common.pieces=0", "common.pieces"),
        ("common.limits.v_max=fast", "common.limits.v_max"),
        ("gen_worlds.column_radius=[0.5, 0.1]", "gen_worlds"),
    ],
)
def test_refusals_name_the_key(override, key, tmp_path):
    with pytest.raises(ConfigError) as info:
        load_params(overrides=[override], cwd=tmp_path)
    msg = str(info.value)
    assert key in msg
    assert "\n" not in msg


def test_bad_preset_and_bad_yaml(tmp_path):
    with pytest.raises(ConfigError, match="unknown preset 'nope'.*tiny"):
        load_params(preset="nope")
    bad = tmp_path / "bad.yaml"
    bad.write_text("gen_worlds: [1, 2\n")
    with pytest.raises(ConfigError, match="invalid YAML"):
        load_params(params_file=bad)
    with pytest.raises(ConfigError, match="no such params file"):
        load_params(params_file=tmp_path / "missing.yaml")


def test_every_field_is_documented():
    rows = describe(Params())
    undocumented = [key for key, _, doc in rows if not doc]
    assert not undocumented, undocumented
    assert "Number of worlds" in field_docs(type(Params().gen_worlds))["count"]


def test_to_dict_round_trips(tmp_path):
    import yaml

    p = load_params(preset="tiny", overrides=["common.rho=3"], cwd=tmp_path)
    f = tmp_path / "resolved.yaml"
    f.write_text(yaml.safe_dump(to_dict(p)))
    assert load_params(params_file=f, cwd=tmp_path) == p


def test_partial_nested_section_starts_from_the_field_default():
    from dataclasses import dataclass, field

    from e2eplan.config import build

    @dataclass
    class Inner:
        a: int = 1
        """a"""
        b: int = 2
        """b"""

    @dataclass
    class Outer:
        inner: Inner = field(default_factory=lambda: Inner(a=5))
        """inner"""

    built = build(Outer, {"inner": {"b": 7}})
    assert built.inner == Inner(a=5, b=7)
    with pytest.raises(ConfigError, match="unknown key 'inner.c'"):
        build(Outer, {"inner": {"c": 1}})


def test_expert_solver_override_keeps_expert_defaults(tmp_path):
    p = load_params(overrides=["record_experts.solver.memory=6"], cwd=tmp_path)
    assert p.record_experts.solver.memory == 6
    assert p.record_experts.solver.max_iterations == type(p.record_experts.solver)().max_iterations


def test_params_yaml_is_the_resolved_default_preset():
    """params.yaml (what dvc repro reads) must equal pipelines/default.yaml resolved; regenerate
    it with `e2eplan params --preset default --yaml` after changing a default."""
    import yaml
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    on_disk = yaml.safe_load((root / "params.yaml").read_text())
    assert on_disk == to_dict(load_params(preset="default", cwd=root))
