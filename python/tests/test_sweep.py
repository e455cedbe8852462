"""fibernet.sweep and fibernet.read: the command line's records and summary, resumed after a
kill, refused on another scene, read back with and without pandas."""

import json
import sys

import fibernet
import pytest
from conftest import without_wall

SCENE = {
    "p": [0.55, 1.0],
    "kappa": [1e-4],
    "nd": [1, 2],
    "sizes": [[3, 7]],
    "placements": 2,
    "annuli": 1,
}
N = 2 * 2 * 2  # points x placements x annuli


def lines(folder):
    return (folder / "records.jsonl").read_text().splitlines()


def by_key(recs):
    return {(r["p"], r["nd"], r["placement"]): without_wall(r) for r in recs}


def test_a_sweep_is_the_command_lines_and_resumes(cli, tmp_path):
    out = tmp_path / "py"
    recs, summ = fibernet.sweep(SCENE, out, threads=2, progress=False)
    assert len(recs) == N == len(lines(out))
    # The command line's sweep of the same scene: the same records and summary.
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps(SCENE))
    cli("sweep", scene, "--out", tmp_path / "cli", "--quiet")
    ref = [json.loads(x) for x in lines(tmp_path / "cli")]
    got = [json.loads(x) for x in lines(out)]
    assert by_key(got) == by_key(ref)
    assert (out / "summary.json").read_text() == (tmp_path / "cli" / "summary.json").read_text()
    assert summ == json.loads((out / "summary.json").read_text())
    # A kill after three records: the rerun keeps them and does only the rest.
    first = lines(out)
    (out / "records.jsonl").write_text("\n".join(first[:3]) + "\n")
    fibernet.sweep(SCENE, out, progress=False)
    again = lines(out)
    assert again[:3] == first[:3] and len(again) == N
    assert by_key(map(json.loads, again)) == by_key(map(json.loads, first))
    # Nothing left to do: no record is added.
    fibernet.sweep(SCENE, out, progress=False)
    assert lines(out) == again


def test_keywords_override_the_scene_and_a_scene_file_path_works(tmp_path):
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps(SCENE))
    recs, summ = fibernet.sweep(scene, tmp_path / "one", p=1.0, nd=2, progress=False)
    recs = recs.to_dict("records") if hasattr(recs, "to_dict") else recs
    assert {(r["p"], r["nd"]) for r in recs} == {(1.0, 2)} and len(recs) == 2
    assert [(q["p"], q["nd"]) for q in summ["points"]] == [(1.0, 2)]


def test_a_folder_of_another_scene_is_refused(tmp_path):
    fibernet.sweep(SCENE, tmp_path / "s", nd=1, p=1.0, placements=1, progress=False)
    with pytest.raises(RuntimeError, match="different scene"):
        fibernet.sweep(SCENE, tmp_path / "s", nd=1, p=1.0, placements=1, kappa=1e-5,
                       progress=False)


@pytest.mark.parametrize(
    "fields,message",
    [
        (dict(p=[0.5, 1.5]), "p[1]"),
        (dict(method="lbfgs"), "method"),
        (dict(nd=[1], sizes=[[7, 7]]), "sizes[0]"),
        (dict(placement=3), "placement"),
        (dict(threads=-1), "threads = -1"),
        (dict(shard="3/2"), "shard"),
    ],
)
def test_a_bad_scene_raises_value_error_naming_the_field(tmp_path, fields, message):
    with pytest.raises(ValueError) as e:
        fibernet.sweep(SCENE, tmp_path / "bad", progress=False, **fields)
    assert message in str(e.value), str(e.value)
    assert not (tmp_path / "bad" / "records.jsonl").exists()


def test_read_gives_a_dataframe_with_pandas_and_dicts_without(tmp_path, monkeypatch):
    out = tmp_path / "r"
    fibernet.sweep(SCENE, out, nd=1, p=1.0, progress=False)
    monkeypatch.setitem(sys.modules, "pandas", None)  # import pandas now fails
    recs, summ = fibernet.read(out)
    assert isinstance(recs, list) and len(recs) == 2
    assert [json.loads(x) for x in lines(out)] == recs
    assert summ["points"][0]["n_all"] == 2 and summ["accuracy"] == 1e-6
    # Judged at another target: the same records, the summary says so.
    assert fibernet.read(out, accuracy=1e-3).summary["accuracy"] == 1e-3
    monkeypatch.undo()
    pd = pytest.importorskip("pandas")
    df, _ = fibernet.read(out)
    assert isinstance(df, pd.DataFrame) and list(df.d_far) == [r["d_far"] for r in recs]
    assert df.attrs["scene"]["p"] == [1.0]
