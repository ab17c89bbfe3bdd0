"""A server that asks for tokens (``--require-token``, as on any non-loopback
address): calls without one are 401 naming ``Authorization``, calls with one made by
``piezolab token create`` work, the live WebSocket included."""

from __future__ import annotations

from pathlib import Path
from typing import Iterator

import pytest

import piezolab
from conftest import EXAMPLES, SINE
from server import Server, piezolab as cli


@pytest.fixture(scope="module")
def guarded(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Server, str]]:
    data: Path = tmp_path_factory.mktemp("guarded")
    s = Server(data, "--require-token")
    token = cli("token", "create", "--name", "tests", "--data", str(data)).strip()
    yield s, token
    s.stop()


def test_without_a_token_only_the_status_answers(guarded: tuple) -> None:
    s, _ = guarded
    anonymous = piezolab.Client(s.url, token="")
    assert anonymous.status().token_required is True
    with pytest.raises(piezolab.ApiError) as e:
        anonymous.stages.list()
    assert (e.value.status, e.value.field) == (401, "Authorization")
    with pytest.raises(piezolab.ApiError) as e:
        piezolab.Client(s.url, token="plt_not-a-token").stages.list()
    assert e.value.status == 401 and "not a valid" in e.value.error


def test_with_a_token_a_run_and_its_live_stream_work(guarded: tuple) -> None:
    s, token = guarded
    assert token.startswith("plt_")
    lab = piezolab.Client(s.url, token=token)
    stage = lab.stages.create("guarded stage")
    model = lab.models.create("000", EXAMPLES / "ming2018-stage.json", stage.id)
    config = lab.configs.create("MPC", EXAMPLES / "mpc.json")
    run = lab.runs.start(stage.id, model.id, config.id, SINE, 0.5)
    with pytest.raises(piezolab.ApiError) as e:
        piezolab.Client(s.url, token="").runs.live(run.id)
    assert e.value.status == 401
    with lab.runs.live(run.id) as stream:
        frames = list(stream)
    assert stream.end is not None and stream.end.status == "completed"
    assert any(isinstance(f, piezolab.BucketsFrame) for f in frames)
    assert lab.runs.wait(run.id).samples >= 0.5 * 5000


def test_the_token_comes_from_the_environment(guarded: tuple, monkeypatch: pytest.MonkeyPatch) -> None:
    s, token = guarded
    monkeypatch.setenv("PIEZOLAB_URL", s.url)
    monkeypatch.setenv("PIEZOLAB_TOKEN", token)
    lab = piezolab.Client()
    assert lab.base_url == s.url and lab.stages.list().total >= 1
