"""A user's scene and case table: "extends" merged as the stages merge it, and a bad one refused before any stage
runs, naming the file, the field and what was expected."""
import os
import re
import subprocess

import pytest

from paths import ROOT
from pilebed import InputError, NotFound, cases, scene


def make(args, tmp_path):
    return subprocess.run(["make", "-n", "--no-print-directory", "-f", "workflows/pipeline.mk", "THREADS=1",
                           f"RUNS={tmp_path / 'runs'}"] + args, cwd=ROOT, capture_output=True, text=True,
                          env={**os.environ, "MAKEFLAGS": ""})


def test_extends_merges_over_the_base_key_by_key(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "mid.json").write_text('{"extends": "tiny", "pile": {"gap": 0.3}, "load": {"rate": 0.2}}')
    (tmp_path / "top.json").write_text('{"extends": "sub/mid.json", "name": "top", "pile": {"diameter": 0.6}}')
    got, files = scene.resolve(str(tmp_path / "top.json"))
    tiny, _ = scene.resolve(os.path.join(ROOT, "workflows", "scales", "tiny.json"))
    assert files == [str(tmp_path / "top.json"), str(tmp_path / "sub" / "mid.json"),
                     os.path.join(ROOT, "workflows", "scales", "tiny.json")]
    assert "extends" not in got
    assert got["name"] == "top"
    assert got["pile"]["diameter"] == 0.6 and got["pile"]["gap"] == 0.3 and got["load"]["rate"] == 0.2
    # everything else is tiny's, by value
    assert got["pile"]["wall_thickness"] == tiny["pile"]["wall_thickness"] == 0.022
    assert got["chamber"] == tiny["chamber"] and got["load"]["settlement"] == tiny["load"]["settlement"]


def test_extends_errors_name_the_file_and_the_field(tmp_path):
    p = tmp_path / "a.json"
    p.write_text('{"extends": "no_such_scale"}')
    with pytest.raises(InputError) as e:
        scene.resolve(str(p))
    assert e.value.path == str(p) and e.value.field == "extends" and "no_such_scale.json" in str(e.value)
    p.write_text('{"extends": "b.json"}')
    (tmp_path / "b.json").write_text('{"extends": "a.json"}')
    with pytest.raises(InputError, match="without a loop"):
        scene.resolve(str(p))
    p.write_text('{"extends": 3}')
    with pytest.raises(InputError, match="extends: expected a base scale's name"):
        scene.resolve(str(p))
    with pytest.raises(NotFound):
        scene.resolve(str(tmp_path / "missing.json"))


def test_the_checked_top_level_keys_are_the_scene_readers():
    src = open(os.path.join(ROOT, "core", "model", "scene.cpp"), encoding="utf-8").read()
    m = re.search(r'r\.only\(j, "", \{([^}]*)\}\)', src)
    assert m, "read_top's list of keys not found in core/model/scene.cpp"
    cpp = re.findall(r'"([a-z_]+)"', m.group(1))
    tool = open(os.path.join(ROOT, "workflows", "tools", "check_inputs.py"), encoding="utf-8").read()
    py = re.findall(r'"([a-z_]+)"', re.search(r"TOP_KEYS = \[([^\]]*)\]", tool).group(1))
    assert py == cpp


def test_case_tables_are_checked_naming_line_and_column(tmp_path):
    good = cases.read_cases()
    assert list(good) == ["single_open", "three_open", "three_closed"]
    assert good["three_closed"].install == "three" and good["three_closed"].cure == ["cure.plug=frozen"]
    bad = tmp_path / "c.tsv"
    for text, field in [("case\tinstall\tlayout\tcure\nx\tx\ttriangle\t-\n", "line 2, column layout"),
                        ("case\tinstall\tlayout\n", "line 1"),
                        ("case\tinstall\tlayout\tcure\nx\tx\tsingle\n", "line 2"),
                        ("case\tinstall\tlayout\tcure\nx\tx\tsingle\t-\ny\tx\tthree\t-\n", "line 3, column layout"),
                        ("# nothing\n", "rows")]:
        bad.write_text(text)
        with pytest.raises(InputError) as e:
            cases.read_cases(str(bad))
        assert e.value.field == field and e.value.path == str(bad), str(e.value)


@pytest.mark.parametrize("what", ["scene path", "scene key", "case file", "case row"])
def test_make_refuses_a_bad_input_before_any_stage(tmp_path, what):
    scene_file, table = tmp_path / "s.json", tmp_path / "c.tsv"
    scene_file.write_text('{"extends": "tiny"}')
    table.write_text("case\tinstall\tlayout\tcure\nsingle_open\tsingle_open\tsingle\t-\n")
    args = {"scene path": [f"SCENE={tmp_path / 'nope.json'}"],
            "scene key": [f"SCENE={scene_file}"],
            "case file": [f"SCENE={scene_file}", f"CASES={tmp_path / 'nope.tsv'}"],
            "case row": [f"SCENE={scene_file}", f"CASES={table}"]}[what]
    if what == "scene key":
        scene_file.write_text('{"extends": "tiny", "pile": {"gap": 0.3}, "piles": {}}')
    if what == "case row":
        table.write_text("case\tinstall\tlayout\tcure\nsingle_open\tsingle_open\tsingle\tcure.plug\n")
    r = make(args, tmp_path)
    assert r.returncode != 0
    assert "pilebed-" not in r.stdout  # no stage command printed, let alone run
    expect = {"scene path": f"{tmp_path / 'nope.json'}: file: expected a readable scene file",
              "scene key": f"{scene_file}: piles: expected a key a scene has",
              "case file": f"{tmp_path / 'nope.tsv'}: file: expected a case table",
              "case row": f"{table}: line 2, column cure: expected key=value overrides"}[what]
    assert expect in r.stderr, r.stderr


def test_a_good_user_scene_passes_and_names_its_scale(tmp_path):
    scene_file = tmp_path / "wide.json"
    scene_file.write_text('{"extends": "tiny", "pile": {"diameter": 0.6}}')
    r = make([f"SCENE={scene_file}", "BUILD=B"], tmp_path)
    assert r.returncode == 0, r.stderr
    assert f"B/pilebed-deposit --shapes {tmp_path}/runs/wide/shapes.h5 --scene {scene_file} " in r.stdout
