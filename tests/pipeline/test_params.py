"""params.yaml is read with libyaml's parser where PyYAML has it, into the same values as
PyYAML's pure-Python safe loader gives."""

from __future__ import annotations

import pytest
import yaml

from pipeline.run import params as pp


def test_the_fast_loader_reads_the_same_params(tmp_path, monkeypatch):
    user = tmp_path / "params.yaml"
    user.write_text(
        "gates:\n  min_recall: 0.5\nextract:\n  max_nodes: 123\n"
        "execution:\n  workers: -1\n  scheduler: null\n"
    )
    for path in (pp.PROJECT_PARAMS, user):
        assert yaml.load(path.read_text(), Loader=pp.YAML_LOADER) == yaml.safe_load(
            path.read_text()
        )
    fast = pp.load_params(user)
    monkeypatch.setattr(pp, "YAML_LOADER", yaml.SafeLoader)
    assert pp.load_params(user) == fast
    assert fast.gates.min_recall == 0.5 and fast.extract.max_nodes == 123


def test_libyaml_is_used_where_pyyaml_has_it():
    expected = yaml.CSafeLoader if yaml.__with_libyaml__ else yaml.SafeLoader
    assert pp.YAML_LOADER is expected


def test_a_params_file_that_is_no_mapping_is_refused(tmp_path):
    bad = tmp_path / "params.yaml"
    bad.write_text("- a list\n")
    with pytest.raises(ValueError, match="mapping of sections"):
        pp.load_params(bad)
