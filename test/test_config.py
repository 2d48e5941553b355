"""The shared config plumbing (crowdnav_dsrnn.config): dict <-> dataclass, dotted paths, YAML with
overrides and its one-line errors."""

from __future__ import annotations

from dataclasses import dataclass, field

import pytest

from crowdnav_dsrnn.config import (apply_overrides, config_differences, convert_fields, field_docs, flatten, from_dict,
                                   load_config, parse_scalars, replace_path, set_dotted, to_dict)


@dataclass(frozen=True)
class Inner:
    """A nested group."""

    rate: float = 1.0
    """A rate (1/s)."""
    pair: tuple[int, int] = (1, 2)
    """Two counts."""


@dataclass(frozen=True)
class Outer:
    """The top level."""

    name: str = "a"
    """A name that spans
    two lines."""
    size: int | None = None
    inner: Inner = field(default_factory=Inner)
    """The nested group."""

    def __post_init__(self) -> None:
        if self.inner.rate < 0:
            raise ValueError(f"inner.rate must be >= 0, got {self.inner.rate}")


def test_dict_round_trip_and_conversion():
    cfg = from_dict(Outer, {"name": "b", "inner": {"rate": 2, "pair": [3, 4]}})
    assert cfg == Outer(name="b", inner=Inner(rate=2.0, pair=(3, 4)))
    assert isinstance(cfg.inner.rate, float)  # YAML's 2 for 2.0
    assert from_dict(Outer, to_dict(cfg)) == cfg
    assert to_dict(cfg)["inner"]["pair"] == [3, 4]
    with pytest.raises(KeyError, match=r"inner: unknown key\(s\) \['nope'\]"):
        from_dict(Outer, {"inner": {"nope": 1}})
    with pytest.raises(TypeError, match="inner.rate must be a number, got 'fast'"):
        from_dict(Outer, {"inner": {"rate": "fast"}})
    with pytest.raises(TypeError, match="size must be an integer, got True"):
        convert_fields(Outer, {"size": True})
    with pytest.raises(ValueError, match="inner.pair: expected 2 values"):
        from_dict(Outer, {"inner": {"pair": [1, 2, 3]}})


def test_dotted_paths():
    data: dict = {"inner": 5}
    set_dotted(data, "inner.rate", 3.0)
    set_dotted(data, "name", "c")
    assert data == {"inner": {"rate": 3.0}, "name": "c"}
    assert flatten({"a": {"b": 1, "c": {"d": 2}}, "e": 3}) == {"a.b": 1, "a.c.d": 2, "e": 3}
    assert replace_path(Outer(), "inner.rate", 4) == Outer(inner=Inner(rate=4.0))
    with pytest.raises(KeyError, match="inner.nope"):
        replace_path(Outer(), "inner.nope", 1)
    assert config_differences({"a": {"b": 1}, "c": 2, "d": 0}, {"a": {"b": 2}, "d": 1}, ignore=("d",)) == \
        [("a.b", 1, 2), ("c", 2, None)]
    with pytest.raises(ValueError, match="must look like key.sub=value"):
        apply_overrides({}, ["rate"])


def test_load_config_from_yaml_with_overrides(tmp_path):
    path = tmp_path / "outer.yaml"
    path.write_text("name: x\ninner:\n  rate: 1e-3\n", encoding="utf-8")
    assert parse_scalars({"a": ["2e3", "e3", "x1e3"]}) == {"a": [2000.0, "e3", "x1e3"]}
    cfg = load_config(Outer, path, ["inner.pair=[5, 6]", "size="])
    assert cfg == Outer(name="x", inner=Inner(rate=1e-3, pair=(5, 6)))
    assert load_config(Outer) == Outer()
    for overrides, message in ((["inner.rate=-1"], "inner.rate must be >= 0"),
                               (["inner.nope=1"], r"unknown key\(s\) \['nope'\]"),
                               (["name=3"], "name must be a string, got 3")):
        with pytest.raises(ValueError, match=f"^invalid outer file {path}: .*{message}") as info:
            load_config(Outer, path, overrides, what="outer file")
        assert "\n" not in str(info.value)
    path.write_text("- 1\n", encoding="utf-8")
    with pytest.raises(ValueError, match="expected a mapping of Outer fields"):
        load_config(Outer, path)
    checked = []
    assert load_config(Outer, check=checked.append) == Outer() and checked == [Outer()]


def test_field_docs():
    assert field_docs(Outer) == {"name": "A name that spans two lines.", "inner": "The nested group."}


def test_a_non_finite_number_in_a_yaml_config_is_refused_naming_the_key(tmp_path):
    """Issue 36: NaN or inf anywhere in a YAML file we read is refused with the file and the key."""
    import pytest

    from crowdnav_dsrnn.sim.config import load_sim_config

    path = tmp_path / "exp.yaml"
    path.write_text("robot:\n  v_pref: .inf\nhumans:\n  radius_range: [0.3, .nan]\n")
    with pytest.raises(ValueError, match=r"exp\.yaml: robot\.v_pref: a non-finite number \(inf\)") as exc:
        load_sim_config(path)
    assert "\n" not in str(exc.value)
    path.write_text("humans:\n  radius_range: [0.3, .nan]\n")
    with pytest.raises(ValueError, match=r"humans\.radius_range\[1\]: a non-finite number"):
        load_sim_config(path)
