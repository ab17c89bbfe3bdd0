"""Stages, models, configurations and the server's own description, against a live
server: what is stored reads back, and what is refused names its field."""

from __future__ import annotations

import pytest

import piezolab
from conftest import EXAMPLES, Bench, example


def test_status_tells_the_version_and_that_loopback_needs_no_token(lab: piezolab.Client) -> None:
    s = lab.status()
    assert s.version.count(".") == 2
    assert s.token_required is False
    assert isinstance(s.running, list)


def test_every_endpoint_the_client_calls_is_in_the_openapi_document(lab: piezolab.Client) -> None:
    paths = lab.openapi()["paths"]
    for path in ["/api/status", "/api/stages", "/api/stages/{id}", "/api/models", "/api/models/{id}",
                 "/api/models/{id}/bode", "/api/configs", "/api/configs/validate", "/api/configs/{id}",
                 "/api/runs", "/api/runs/{id}", "/api/runs/{id}/stop", "/api/runs/{id}/estop",
                 "/api/runs/{id}/config", "/api/runs/{id}/events", "/api/runs/{id}/report",
                 "/api/runs/{id}/recording", "/api/runs/{id}/live", "/api/runs/{id}/plot/{file}",
                 "/api/comparison", "/api/jobs", "/api/jobs/{id}", "/api/diagnoses",
                 "/api/diagnoses/{id}", "/api/diagnoses/{id}/accept", "/api/diagnoses/{id}/plot/{file}",
                 "/api/recordings", "/api/recordings/{id}", "/api/recordings/{id}/data",
                 "/api/shares", "/api/shares/{id}", "/api/share/{token}", "/api/share/{token}/recording"]:
        assert path in paths, path


def test_a_new_database_holds_the_two_example_stages(lab: piezolab.Client) -> None:
    names = [s.name for s in lab.stages.all()]
    assert any("000" in n for n in names) and any("001" in n for n in names)
    rates = sorted({m.sample_rate_hz for m in lab.models.all() if m.provenance != {"source": "upload"}})
    assert 5000.0 in rates and 20000.0 in rates


def test_a_stage_is_created_renamed_listed_and_deleted(lab: piezolab.Client) -> None:
    st = lab.stages.create("rename me", "first")
    assert lab.stages.get(st.id).description == "first" and st.limits is None
    assert lab.stages.update(st.id, "renamed", "second").name == "renamed"
    page = lab.stages.list(limit=1, offset=0)
    assert page.limit == 1 and len(page.items) == 1 and page.total >= 3
    assert st.id in [s.id for s in lab.stages.all()]
    lab.stages.delete(st.id)
    with pytest.raises(piezolab.ApiError) as e:
        lab.stages.get(st.id)
    assert e.value.status == 404 and str(st.id) in e.value.error


def test_a_taken_stage_name_is_409_naming_the_field(lab: piezolab.Client, bench: Bench) -> None:
    with pytest.raises(piezolab.ApiError) as e:
        lab.stages.create(bench.stage.name)
    assert (e.value.status, e.value.field) == (409, "name")


def test_a_model_reads_back_with_its_rate_and_bode_plot(lab: piezolab.Client, bench: Bench) -> None:
    m = lab.models.get(bench.model.id)
    assert m.sample_rate_hz == example("ming2018-stage")["sample_rate_hz"] == 5000
    assert m.stage_id == bench.stage.id
    svg = lab.models.bode(m.id)
    assert b"<svg" in svg[:300]
    assert lab.models.bode(m.id, format="png")[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_broken_model_is_refused_and_not_stored(lab: piezolab.Client) -> None:
    doc = example("ming2018-stage")
    doc["sample_rate_hz"] = -5
    before = lab.models.list().total
    with pytest.raises(piezolab.ApiError) as e:
        lab.models.create("broken", doc)
    assert e.value.status == 422 and e.value.field and e.value.field.startswith("model")
    assert lab.models.list().total == before


def test_an_invalid_gain_is_refused_naming_the_field_and_its_range(lab: piezolab.Client) -> None:
    bad = example("mpc")
    bad["controller"]["r0"] = -1.0
    before = lab.configs.list().total
    with pytest.raises(piezolab.ApiError) as e:
        lab.configs.create("bad", bad)
    err = e.value
    assert err.status == 422
    assert err.field is not None and err.field.endswith("r0")
    assert err.allowed == "finite and >= 0"
    assert err.body == {"error": err.error, "field": err.field, "allowed": err.allowed}
    assert lab.configs.list().total == before
    with pytest.raises(piezolab.ApiError) as e2:
        lab.configs.validate(bad)
    assert e2.value.field == err.field


def test_configs_validate_update_and_delete(lab: piezolab.Client) -> None:
    checked = lab.configs.validate(EXAMPLES / "ff-mpc-i.json")
    assert checked["kind"] == "mpc"
    c = lab.configs.create("to change", EXAMPLES / "mpc.json")
    assert c.kind == "mpc" and c.config["controller"]["np"] == 4
    doc = example("mpc")
    doc["controller"]["np"] = 6
    assert lab.configs.update(c.id, "changed", doc).config["controller"]["np"] == 6
    lab.configs.delete(c.id)
    with pytest.raises(piezolab.ApiError) as e:
        lab.configs.get(c.id)
    assert e.value.status == 404


def test_a_bad_page_size_is_400_naming_limit(lab: piezolab.Client) -> None:
    with pytest.raises(piezolab.ApiError) as e:
        lab.stages.list(limit=100000)
    assert e.value.status == 400 and e.value.field == "limit"
