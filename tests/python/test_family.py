"""havis.family: the same report here, floor by floor by hand and through a 2-worker Dask
LocalCluster, equal to `havis family`'s JSON; its options' errors name the field."""

import json
import subprocess

import pytest

import havis

# Two classes, one floor each, short runs: about a second here.
KW = dict(floors=1, classes=["slope", "vc"], modes=["hybrid"], settle_s=5.0, duration_s=15.0)


@pytest.fixture(scope="module")
def local():
    return havis.family(**KW)


def test_report_content(local):
    r = local
    assert r["complete"] and [f["class"] for f in r["floors"]] == ["slope", "vc"]
    assert [p["label"] for p in r["plants"]] == ["nominal", "drifted"]
    # hybrid, then the references added: hybrid-fixed and feedforward, on 2 floors x 2 plants.
    assert len(r["cases"]) == 2 * 2 * 3
    for c in r["cases"]:
        assert len(c["band_median_h1"]) == 4
        if c["mode"] == "hybrid-fixed" and r["plants"][c["plant"]]["label"] == "nominal":
            # On the nominal plant the nominal design is the truth: hybrid-fixed is the oracle.
            assert c["oracle_ratio"] == [1.0] * 4 and c["fixed_ratio"] == [1.0] * 4
        if c["mode"] == "feedforward":
            assert c["feedforward_ratio"] == [1.0] * 4
    assert len(r["criteria"]) == 4


def test_floors_by_hand_and_a_dask_cluster_give_the_same_report(local):
    distributed = pytest.importorskip("dask.distributed")
    opts = json.dumps(
        {
            "floors_per_class": 1,
            "classes": ["slope", "vc"],
            "population": 0,
            "seed": 1,
            "level_mps2": [1e-3, 0.3],
            "modes": ["hybrid"],
        }
    )
    config = "[evaluate]\nsettle_s = 5.0\nduration_s = 15.0\n"
    parts = [havis.family_run(i, config, opts) for i in (1, 0)]
    by_hand = havis.family_report(config, opts, parts)
    kw = {k: v for k, v in KW.items() if k not in ("settle_s", "duration_s")}
    here = havis.family(config, **kw)
    assert by_hand == here == local
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster, distributed.Client(cluster) as client:
        assert havis.family(config, client=client, **kw) == here


def test_the_cli_writes_the_same_report(local, havis_cli, tmp_path):
    subprocess.run(
        [str(havis_cli), "family", "--floors", "1", "--classes", "slope,vc", "--modes", "hybrid",
         "--settle", "5", "--duration", "15", "--out", str(tmp_path)],
        check=True, capture_output=True,
    )
    j = json.loads((tmp_path / "family.json").read_text())
    for k in ("floors", "plants", "cases", "summary", "criteria"):
        assert j[k] == local[k], k


@pytest.mark.parametrize(
    "kw, field",
    [
        (dict(floors=0), "floors_per_class"),
        (dict(classes=["carpet"]), "family.classes"),
        (dict(levels_mps2=(0.1, 0.01)), "level_mps2"),
        (dict(population=10**6), "population"),
        (dict(modes=["bogus"]), "mode"),
    ],
)
def test_bad_options_name_the_field(kw, field):
    with pytest.raises(ValueError, match=field):
        havis.family(**kw)


def test_rows_of_other_options_are_refused():
    opts = json.dumps({"floors_per_class": 1, "classes": ["slope"], "population": 0, "seed": 1,
                       "level_mps2": [1e-3, 0.3], "modes": ["hybrid"]})
    other = opts.replace('"seed": 1', '"seed": 2')
    config = "[evaluate]\nsettle_s = 5.0\nduration_s = 15.0\n"
    part = havis.family_run(0, config, opts)
    with pytest.raises(ValueError, match="fingerprint"):
        havis.family_report(config, other, [part])
