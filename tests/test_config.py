"""Config layering and every error path, against the toy plugins."""

from __future__ import annotations

import copy

import pytest
from conftest import TOY_CONFIG

from framework.config import load_config, load_config_text
from framework.engine import Engine
from framework.errors import ConfigError


def engine_for(path, pm):
    return Engine(load_config(path), pm=pm)


def test_valid_config_builds_the_graph(write_yaml, toy_pm):
    path = write_yaml("base.yaml", TOY_CONFIG)
    eng = engine_for(path, toy_pm)
    assert eng.graph.segmenter.params.min_height_m == 0.05
    assert eng.graph.branches["small"] is None
    assert eng.graph.branches["big"].pose.name == "toy_centroid"
    assert eng.graph.segmenter.seed == 3


def test_site_overlay_deep_merges_mappings_and_replaces_scalars(write_yaml, toy_pm):
    write_yaml("base.yaml", TOY_CONFIG)
    site = write_yaml("sites/a.yaml", {"extends": "../base.yaml",
                                      "classifier": {"params": {"big_area_m2": 0.05}}})
    loaded = load_config(site)
    assert loaded.config.classifier.plugin == "toy_area"  # kept from the base
    assert loaded.config.classifier.params == {"big_area_m2": 0.05}
    assert loaded.config.segmenter.params == {"min_height_m": 0.05}
    assert len(loaded.files) == 2 and loaded.files[-1].endswith("a.yaml")
    assert engine_for(site, toy_pm).graph.classifier.params.big_area_m2 == 0.05


def test_changing_a_plugin_replaces_its_whole_entry(write_yaml, toy_pm):
    base = copy.deepcopy(TOY_CONFIG)
    write_yaml("base.yaml", base)
    site = write_yaml("site.yaml", {"extends": "base.yaml", "segmenter": {"plugin": "other_seg"}})
    loaded = load_config(site)
    assert loaded.config.segmenter.plugin == "other_seg"
    assert loaded.config.segmenter.params == {}  # the old plugin's params did not leak in


def test_route_switched_to_drop_and_back(write_yaml):
    write_yaml("base.yaml", TOY_CONFIG)
    site = write_yaml("site.yaml", {"extends": "base.yaml", "routes": {"big": "drop"}})
    assert load_config(site).config.routes["big"] == "drop"


def test_lists_replace(write_yaml):
    base = copy.deepcopy(TOY_CONFIG)
    base["segmenter"]["params"] = {"xs": [1, 2, 3]}
    write_yaml("base.yaml", base)
    site = write_yaml("site.yaml", {"extends": "base.yaml", "segmenter": {"params": {"xs": [9]}}})
    assert load_config(site).config.segmenter.params["xs"] == [9]


def expect_error(fn, *fragments):
    with pytest.raises(ConfigError) as info:
        fn()
    msg = str(info.value)
    for frag in fragments:
        assert frag in msg, msg
    return msg


def test_unknown_plugin_names_file_path_and_suggests(write_yaml, toy_pm):
    cfg = copy.deepcopy(TOY_CONFIG)
    cfg["segmenter"]["plugin"] = "toy_dept"
    path = write_yaml("bad.yaml", cfg)
    expect_error(lambda: engine_for(path, toy_pm), str(path), "segmenter.plugin", "toy_dept",
                 "did you mean 'toy_depth'")


def test_unknown_param_in_site_layer_names_that_file(write_yaml, toy_pm):
    write_yaml("base.yaml", TOY_CONFIG)
    site = write_yaml("site.yaml", {"extends": "base.yaml",
                                    "routes": {"big": {"pose": {"params": {"min_pionts": 5}}}}})
    expect_error(lambda: engine_for(site, toy_pm), str(site), "routes.big.pose.params.min_pionts",
                 "did you mean 'min_points'")


def test_wrong_param_type(write_yaml, toy_pm):
    cfg = copy.deepcopy(TOY_CONFIG)
    cfg["classifier"]["params"]["big_area_m2"] = "large"
    path = write_yaml("bad.yaml", cfg)
    expect_error(lambda: engine_for(path, toy_pm), "classifier.params.big_area_m2", "'large'")


def test_out_of_range_param(write_yaml, toy_pm):
    cfg = copy.deepcopy(TOY_CONFIG)
    cfg["classifier"]["params"]["big_area_m2"] = -1
    path = write_yaml("bad.yaml", cfg)
    expect_error(lambda: engine_for(path, toy_pm), "classifier.params.big_area_m2", "greater than 0")


def test_unknown_top_level_key_suggests(write_yaml):
    cfg = copy.deepcopy(TOY_CONFIG)
    cfg["segmentr"] = {}
    path = write_yaml("bad.yaml", cfg)
    expect_error(lambda: load_config(path), "unknown key 'segmentr'", "did you mean 'segmenter'")


def test_missing_base_file(write_yaml):
    path = write_yaml("site.yaml", {"extends": "nope.yaml"})
    expect_error(lambda: load_config(path), str(path), "extends", "nope.yaml", "not found")


def test_missing_config_file(tmp_path):
    expect_error(lambda: load_config(tmp_path / "absent.yaml"), "absent.yaml", "not found")


def test_extends_cycle(write_yaml):
    write_yaml("a.yaml", {"extends": "b.yaml"})
    b = write_yaml("b.yaml", {"extends": "a.yaml"})
    expect_error(lambda: load_config(b), "cycle")


def test_unrouted_label(write_yaml, toy_pm):
    cfg = copy.deepcopy(TOY_CONFIG)
    del cfg["routes"]["small"]
    path = write_yaml("bad.yaml", cfg)
    expect_error(lambda: engine_for(path, toy_pm), "routes", "'small'", "no route")


def test_route_for_label_never_emitted(write_yaml, toy_pm):
    cfg = copy.deepcopy(TOY_CONFIG)
    cfg["routes"]["bigg"] = "drop"
    path = write_yaml("bad.yaml", cfg)
    expect_error(lambda: engine_for(path, toy_pm), "routes.bigg", "never emits", "did you mean 'big'")


def test_stage_of_wrong_kind(write_yaml, toy_pm):
    cfg = copy.deepcopy(TOY_CONFIG)
    cfg["routes"]["big"]["grouper"]["plugin"] = "toy_centroid"  # a pose plugin
    path = write_yaml("bad.yaml", cfg)
    expect_error(lambda: engine_for(path, toy_pm), "routes.big.grouper.plugin", "unknown grouper plugin")


def test_yaml_syntax_error_has_line_number(write_yaml):
    path = write_yaml("bad.yaml", "seed: 1\nsegmenter: {plugin: x\nclassifier: y\n")
    expect_error(lambda: load_config(path), str(path), "YAML syntax error", "line 3")


def test_top_level_must_be_mapping(write_yaml):
    path = write_yaml("bad.yaml", "- a\n- b\n")
    expect_error(lambda: load_config(path), "must be a mapping")


def test_alias_bomb_refused(write_yaml):
    lines = ["a: &a [x, x, x, x, x, x, x, x, x]"]
    for i in range(1, 10):
        prev = chr(ord("a") + i - 1)
        cur = chr(ord("a") + i)
        lines.append(f"{cur}: &{cur} [" + ", ".join([f"*{prev}"] * 9) + "]")
    path = write_yaml("bomb.yaml", "\n".join(lines) + "\n")
    expect_error(lambda: load_config(path), "aliases")


def test_deep_nesting_refused(write_yaml):
    text = "seed: 0\nx: " + "[" * 200 + "]" * 200 + "\n"
    path = write_yaml("deep.yaml", text)
    expect_error(lambda: load_config(path), "deep")


def test_python_tags_are_not_executed(write_yaml):
    path = write_yaml("evil.yaml", "seed: !!python/object/apply:os.system ['echo pwned']\n")
    expect_error(lambda: load_config(path), "YAML")


def test_config_text_roundtrip(write_yaml):
    loaded = load_config(write_yaml("base.yaml", TOY_CONFIG))
    again = load_config_text(loaded.text)
    assert again.config == loaded.config


def test_config_diff_lists_site_changes(write_yaml, capsys):
    from framework.cli import main

    base = write_yaml("base.yaml", TOY_CONFIG)
    site = write_yaml("site.yaml", {"extends": "base.yaml", "seed": 9,
                                    "classifier": {"params": {"big_area_m2": 0.05}},
                                    "routes": {"small": {"kind": "box", "grouper": {"plugin": "toy_single"},
                                                         "pose": {"plugin": "toy_centroid"}}}})
    assert main(["config", "diff", str(base), str(site)]) == 0
    out = capsys.readouterr().out
    assert "~ classifier.params.big_area_m2: 0.02 -> 0.05" in out
    assert "~ seed: 3 -> 9" in out
    assert "~ routes.small: 'drop' -> None" not in out
    assert "+ routes.small.grouper.plugin: 'toy_single'" in out
    assert main(["config", "diff", str(base), str(base)]) == 0
    assert "no differences" in capsys.readouterr().out


def test_cell_extrinsics_and_roi_validate(write_yaml, toy_pm, two_box_scene):
    capture, _ = two_box_scene
    cfg = copy.deepcopy(TOY_CONFIG)
    # pallet frame: origin 2.8 m below the camera on the floor, z up
    T = [[1, 0, 0, 0], [0, -1, 0, 0], [0, 0, -1, 2.8], [0, 0, 0, 1]]
    cfg["cell"] = {"pallet_from_camera": T, "roi": {"x_m": [-0.1, 1.0], "z_m": [0.0, 2.0]}}
    eng = engine_for(write_yaml("cell.yaml", cfg), toy_pm)
    result = eng.run(capture)
    # the box at x=-0.25 lies outside x_m and is rejected with a reason
    assert len(result.items) == 1 and abs(result.items[0].center[0] - 0.30) < 0.01
    assert len(result.failures) == 1 and "region of interest" in result.failures[0].reason
    bad = copy.deepcopy(cfg)
    bad["cell"]["pallet_from_camera"] = [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
    expect_error(lambda: load_config(write_yaml("bad.yaml", bad)), "cell.pallet_from_camera", "rotation")
    bad = copy.deepcopy(cfg)
    bad["cell"]["roi"]["x_m"] = [1.0, -1.0]
    expect_error(lambda: load_config(write_yaml("bad2.yaml", bad)), "cell.roi.x_m", "min must be below max")


def test_duplicates_section_validates(write_yaml):
    cfg = copy.deepcopy(TOY_CONFIG)
    cfg["duplicates"] = {"min_shared_fraction": 0.9, "same_level_m": 0.03}
    spec = load_config(write_yaml("dup.yaml", cfg)).config.duplicates
    assert spec.enabled and spec.min_shared_fraction == 0.9 and spec.same_level_m == 0.03
    cfg["duplicates"] = {"min_shared_fraction": 0.3}
    expect_error(lambda: load_config(write_yaml("bad.yaml", cfg)), "duplicates.min_shared_fraction", "0.5")
    cfg["duplicates"] = {"same_level": 0.03}
    expect_error(lambda: load_config(write_yaml("bad2.yaml", cfg)), "duplicates.same_level", "")
