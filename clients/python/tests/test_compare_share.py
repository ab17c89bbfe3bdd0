"""Comparison tables as DataFrames, and share links that need only their token."""

from __future__ import annotations

import pytest
import requests

import piezolab
from conftest import SINE


@pytest.fixture(scope="module")
def two_runs(lab: piezolab.Client) -> list[piezolab.Run]:
    from conftest import new_bench
    b = new_bench(lab)
    runs = []
    for config in (b.mpc, b.ff_mpc_i):
        run = lab.runs.start(b.stage.id, b.model.id, config.id, SINE, 0.4, label=config.name)
        runs.append(lab.runs.wait(run.id))
    return runs


def test_the_comparison_dataframe_holds_each_runs_metrics(lab: piezolab.Client,
                                                          two_runs: list) -> None:
    table = lab.comparison([r.id for r in two_runs])
    df = table.to_dataframe()
    assert list(df.columns) == [r.id for r in two_runs]
    for r in two_runs:
        assert df.loc["rmse_um", r.id] == pytest.approx(r.metrics.rmse_um, rel=1e-12)
        assert df.loc["maxe_um", r.id] == pytest.approx(r.metrics.maxe_um, rel=1e-12)
        assert df.attrs["labels"][r.id] == r.label
    best = min(two_runs, key=lambda r: r.metrics.rmse_um)
    assert table.best_run("rmse_um") == best.id == df.attrs["best"]["rmse_um"]
    # Two periods of a sine: no step metrics, no delay-shifted J (it needs three); the
    # server leaves out the rows no run has.
    assert list(df.index) == ["rmse_um", "maxe_um", "rmse_pct", "maxe_pct"]
    assert not df.isna().any().any()


def test_the_comparison_as_text(lab: piezolab.Client, two_runs: list) -> None:
    ids = [r.id for r in two_runs]
    assert "RMSE" in lab.comparison_text(ids, "md")
    csv = lab.comparison_text(ids, "csv").splitlines()
    assert csv[0] == "metric," + ",".join(r.label for r in two_runs)
    with pytest.raises(piezolab.ApiError) as e:
        lab.comparison_text(ids, "xls")
    assert (e.value.status, e.value.field) == (400, "format")
    with pytest.raises(piezolab.ApiError) as e:
        lab.comparison([])
    assert (e.value.status, e.value.field) == (400, "runs")


def test_a_shared_comparison_is_read_with_its_token_alone(lab: piezolab.Client,
                                                          two_runs: list) -> None:
    share = lab.shares.share_comparison([r.id for r in two_runs])
    assert share.token and share.kind == "comparison"
    anonymous = piezolab.Client(lab.base_url, token="")
    view = anonymous.shares.view(share.token)
    assert view.kind == "comparison" and [r.id for r in view.runs] == share.run_ids
    assert view.table is not None
    assert view.table.best_run("rmse_um") == lab.comparison(share.run_ids).best_run("rmse_um")
    rec = anonymous.shares.recording(share.token, run_id=two_runs[1].id)
    assert len(rec) == two_runs[1].samples
    assert requests.get(lab.shares.url(share), timeout=30).status_code == 200
    listed = [s for s in lab.shares.list() if s.id == share.id]
    assert listed and listed[0].token is None and listed[0].revoked_at is None
    lab.shares.revoke(share.id)
    with pytest.raises(piezolab.ApiError) as e:
        anonymous.shares.view(share.token)
    assert e.value.status == 404


def test_a_shared_run_shows_only_that_run(lab: piezolab.Client, two_runs: list) -> None:
    share = lab.shares.share_run(two_runs[0].id)
    view = lab.shares.view(share.token)
    assert view.kind == "run" and [r.id for r in view.runs] == [two_runs[0].id]
    with pytest.raises(piezolab.ApiError) as e:
        lab.shares.recording(share.token, run_id=two_runs[1].id)
    assert e.value.status == 404
