"""Policy server and client: a real checkpoint served on loopback, bad messages, many requests,
embodiment and token checks, safetensors only."""

from __future__ import annotations

import json
import shutil
import socket
import struct
import threading
import time

import numpy as np
import pytest

from cotrain import wire


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    from cotrain.train import train
    from cotrain.train_config import load_train_config
    from umi2robot.synth.robot_demos import RobotDemoConfig, write_robot_demos

    root = tmp_path_factory.mktemp("serve")
    write_robot_demos(root / "robot", RobotDemoConfig(episodes=1, seconds=3.0, resolution=32, codec="h264"))
    config = load_train_config(None, data={
        "datasets": [{"path": str(root / "robot"), "source": "robot"}], "model": {"preset": "tiny", "backbone": {"image_size": 32}},
        "batch_size": 2, "steps": 2, "checkpoint_dir": str(root / "ckpt"), "threads": 1, "eval": {"held_out_episodes": 0}})
    return train(config, resume=False, log=lambda *a: None).checkpoint


def observation(rng, state_dim=89):
    return {"images": {s: rng.integers(0, 255, (32, 32, 3), dtype=np.uint8) for s in ("head", "left_wrist", "right_wrist")},
            "state": rng.normal(size=state_dim).astype(np.float32), "task": "fold the red shirt: grasp"}


@pytest.fixture(scope="module")
def server(checkpoint):
    from cotrain.policy import Policy
    from cotrain.serve import PolicyServer

    s = PolicyServer(Policy.load(checkpoint), host="127.0.0.1", port=0, max_bytes=2**20, idle_timeout_s=10).start()
    yield s
    s.close()


def test_wire_round_trip_and_malformed_frames():
    arrays = {"a": np.arange(6, dtype=np.float32).reshape(2, 3), "b": np.array([True, False]), "c": np.zeros((0, 4))}
    frame = wire.encode("infer", arrays, task="x")
    header, out = wire.decode(frame[8:])
    assert header["type"] == "infer" and header["task"] == "x"
    for k, v in arrays.items():
        np.testing.assert_array_equal(out[k], v)
        assert out[k].dtype == v.dtype
    with pytest.raises(TypeError, match="object"):
        wire.encode("x", {"bad": np.array([object()])})
    for payload in [b"", struct.pack(">I", 99) + b"{}", struct.pack(">I", 2) + b"[]", struct.pack(">I", 3) + b"\xff\xfe{",
                    _payload({"type": "x", "arrays": [{"name": "a", "dtype": "float32", "shape": [1000]}]}),
                    _payload({"type": "x", "arrays": [{"name": "a", "dtype": "object", "shape": [1]}]}),
                    _payload({"type": "x", "arrays": [{"name": "a", "dtype": "uint8", "shape": [-1]}]}),
                    _payload({"type": "x", "arrays": []}) + b"extra"]:
        with pytest.raises(wire.MessageError):
            wire.decode(payload)


def _payload(header: dict) -> bytes:
    import json

    h = json.dumps(header).encode()
    return struct.pack(">I", len(h)) + h


def test_client_gets_the_same_chunk_as_the_local_policy(checkpoint, server):
    from cotrain.policy import Policy
    from cotrain.serve import PolicyClient

    local = Policy.load(checkpoint)  # a fresh policy: same noise stream as the server's first call
    rng = np.random.default_rng(0)
    obs = observation(rng)
    prefix = rng.normal(size=(2, 25))
    with PolicyClient(server.address, "x2w", 25, 89) as client:
        assert client.spec["chunk"] == 8 and client.spec["max_delay"] == 3
        remote = client(obs, prefix)
    expected = Policy.load(checkpoint)(obs, prefix)
    assert remote.shape == (8, 25)
    np.testing.assert_allclose(remote, expected, atol=1e-5)
    np.testing.assert_array_equal(remote[:2], prefix)  # the committed prefix comes back unchanged
    assert local.spec.embodiment == "x2w"


def test_embodiment_mismatch_is_one_clear_error(server):
    from cotrain.serve import PolicyClient

    with pytest.raises(ValueError, match="embodiment mismatch.*dualarm.*x2w"):
        PolicyClient(server.address, "dualarm", 14, 60)


def _raw(address, data: bytes, expect: int = 1) -> list[dict]:
    """Send raw bytes; the headers of up to `expect` replies (fewer when the server hangs up)."""
    with socket.create_connection(address, timeout=10) as sock:
        sock.sendall(data)
        replies = []
        while len(replies) < expect:
            message = wire.receive(sock)
            if message is None:
                break
            replies.append(message[0])
        return replies


def test_a_burst_of_bad_messages_gets_errors_and_the_server_keeps_serving(server):
    from cotrain.serve import PolicyClient

    address = server.address
    hello = wire.encode("hello", token="", embodiment="x2w", action_dim=25, state_dim=89)
    bad_in_stream = [
        wire.MAGIC + struct.pack(">I", 7) + struct.pack(">I", 3) + b"{{{",  # header not JSON
        wire.encode("infer", {"prefix": np.zeros((2, 25))}),  # no state
        wire.encode("infer", {"state": np.zeros(89, np.float32), "images.tail": np.zeros((8, 8, 3), np.uint8)}),
        wire.encode("infer", {"state": np.zeros(89, np.float32), "images.head": np.zeros((8, 8), np.uint8)}),  # not RGB
        wire.encode("infer", {"state": np.zeros(12, np.float32)}),  # wrong state size
        wire.encode("infer", {"state": np.zeros(89, np.float32), "prefix": np.zeros((9, 25))}),  # prefix too long
        wire.encode("dance"),
    ]
    replies = _raw(address, hello + b"".join(bad_in_stream) + wire.encode("ping"), expect=len(bad_in_stream) + 2)
    kinds = [r["type"] for r in replies]
    assert kinds == ["ready"] + ["error"] * len(bad_in_stream) + ["pong"], kinds  # the connection kept serving
    assert _raw(address, wire.encode("infer", {"state": np.zeros(89, np.float32)}))[0]["type"] == "error"  # no hello
    # frames that break the stream: answered, that connection closed, the server still serves
    for data in [b"GET / HTTP/1.1\r\n\r\n", wire.MAGIC + struct.pack(">I", 2**31) + b"x" * 100]:
        replies = _raw(address, data + wire.encode("ping"), expect=2)
        assert [r["type"] for r in replies] == ["error"]  # and no pong: the connection was closed
    with socket.create_connection(address) as sock:  # a half-sent frame, then a hang-up
        sock.sendall(wire.encode("ping")[:6])
    with PolicyClient(address, "x2w", 25, 89) as client:
        assert client(observation(np.random.default_rng(1))).shape == (8, 25)


def test_many_requests_from_several_clients(server):
    from cotrain.serve import PolicyClient

    before = server.requests
    results, errors = [], []

    def worker(seed):
        try:
            rng = np.random.default_rng(seed)
            with PolicyClient(server.address, "x2w", 25, 89) as client:
                for _ in range(25):
                    results.append(client(observation(rng), rng.normal(size=(1, 25))))
        except Exception as e:  # noqa: BLE001 - reported below
            errors.append(e)

    threads = [threading.Thread(target=worker, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors and len(results) == 100 and server.requests - before == 100
    assert all(r.shape == (8, 25) and np.isfinite(r).all() for r in results)


def test_token_and_binding_rules(checkpoint):
    from cotrain.policy import CheckpointError, Policy
    from cotrain.serve import PolicyClient, PolicyServer

    policy = Policy.load(checkpoint)
    with pytest.raises(ValueError, match="needs an access token"):
        PolicyServer(policy, host="0.0.0.0", port=0)
    for token in ("s3cret", "clé-ß-東京"):  # any Unicode token: a wrong guess must not lock the right one out
        s = PolicyServer(policy, host="127.0.0.1", port=0, token=token).start()
        try:
            with pytest.raises(ValueError, match="token"):
                PolicyClient(s.address, "x2w", 25, 89, token=token[::-1])
            with PolicyClient(s.address, "x2w", 25, 89, token=token) as client:
                assert client.spec["embodiment"] == "x2w"
        finally:
            s.close()
    (checkpoint.parent / "pickled").mkdir()
    (checkpoint.parent / "pickled" / "model.pt").write_bytes(b"\x80\x04")
    with pytest.raises(CheckpointError, match="pickle"):
        Policy.load(checkpoint.parent / "pickled")


def test_evaluate_writes_success_rates_that_dagger_alloc_reads(checkpoint, tmp_path):
    import json

    from typer.testing import CliRunner

    from umi2robot.cli import app

    runner = CliRunner()
    out = tmp_path / "success.json"
    result = runner.invoke(app, ["evaluate", str(checkpoint), "--seed", "99000", "--resolution", "32",
                                 "--latency-ms", "100", "--success-out", str(out)])
    assert result.exit_code == 0, result.output
    rates = json.loads(out.read_text())
    assert list(rates) == ["reach", "grasp", "lift", "fold one side over", "release", "retreat"]
    assert all(0.0 <= r <= 1.0 for r in rates.values())
    result = runner.invoke(app, ["dagger-alloc", "--file", str(out), "--budget", "60", "--json"])
    assert result.exit_code == 0, result.output
    rows = json.loads(result.output)["subtasks"]
    assert sum(r["trajectories"] for r in rows) == 60 and len(rows) == 6
    result = runner.invoke(app, ["evaluate", str(checkpoint), "--seed", "99000", "--resolution", "32", "--chained", "--json"])
    assert result.exit_code == 0, result.output
    chained = json.loads(result.output)
    assert chained["chained"] and list(chained["per_subtask"]) == list(rates)
    assert chained["all_subtasks"] == float(all(a["success"] for a in chained["attempts"]))
    result = runner.invoke(app, ["evaluate", str(tmp_path)])
    assert result.exit_code != 0 and "model.safetensors" in result.output


def test_the_runtime_drives_a_remote_policy(server):
    from cotrain.runtime import RealTimeRunner, RuntimeConfig
    from cotrain.serve import PolicyClient

    sent = []
    obs = observation(np.random.default_rng(2))
    with PolicyClient(server.address, "x2w", 25, 89) as client:
        runner = RealTimeRunner(client, lambda: obs, sent.append, np.zeros(25), RuntimeConfig(max_delay=client.spec["max_delay"]))
        runner.run(1.0)
    assert len(sent) == 30 and len(runner.scheduler.rounds) >= 3
    first = runner.scheduler.rounds[0].start_step
    assert np.isfinite(np.array(sent)).all() and first == 0


def _frame(header_bytes: bytes, body: bytes = b"") -> bytes:
    payload = struct.pack(">I", len(header_bytes)) + header_bytes + body
    return wire.MAGIC + struct.pack(">I", len(payload)) + payload


def test_hostile_headers_are_refused_before_any_work():
    hostile = {
        "deep": b'{"type": "x", "a": ' + b"[" * 100_000 + b"]" * 100_000 + b"}",
        "deep within 64 KiB": b'{"type": "x", "a": ' + b"[" * 30_000 + b"]" * 30_000 + b"}",
        "nine deep": b'{"type": "x", "a": [[[[[[[[[]]]]]]]]]}',
        "long int": b'{"type": "x", "n": ' + b"9" * 5000 + b"}",
        "nan": b'{"type": "x", "n": NaN}',
        "wrapping shape": json.dumps({"type": "x", "arrays": [{"name": "a", "dtype": "uint8", "shape": [2**32, 2**32]}]}).encode(),
        "huge shape": json.dumps({"type": "x", "arrays": [{"name": "a", "dtype": "uint8", "shape": [2**64]}]}).encode(),
        "float shape": json.dumps({"type": "x", "arrays": [{"name": "a", "dtype": "uint8", "shape": [1.5]}]}).encode(),
        "many arrays": json.dumps({"type": "x", "arrays": [{"name": f"a{i}", "dtype": "uint8", "shape": [0]}
                                                           for i in range(600)]}).encode(),
    }
    for name, header in hostile.items():
        with pytest.raises(wire.MessageError):  # (a shape whose int64 product wraps to 0 once decoded as empty)
            wire.decode(_frame(header)[8:])


def test_an_unauthenticated_peer_costs_little(checkpoint):
    from cotrain.policy import Policy
    from cotrain.serve import PRE_AUTH_MAX_BYTES, PolicyClient, PolicyServer

    s = PolicyServer(Policy.load(checkpoint), host="127.0.0.1", port=0, token="s3cret", max_bytes=32 * 2**20).start()
    try:
        big = wire.encode("ping", {"blob": np.zeros(PRE_AUTH_MAX_BYTES, np.uint8)})
        # refused from its length field alone: the reply comes though the frame was never sent in full
        replies = _raw(s.address, big[:8], expect=2)
        assert [r["type"] for r in replies] == ["error"] and "exceeds the limit" in replies[0]["message"]
        wrong = wire.encode("hello", token="guess", embodiment="x2w", action_dim=25, state_dim=89)
        replies = _raw(s.address, wrong * 5, expect=5)
        assert [r["type"] for r in replies] == ["error"] * 3  # then the connection is closed
        start = time.perf_counter()
        _raw(s.address, wrong, expect=1)
        assert time.perf_counter() - start >= 0.2  # each wrong token waits
        with PolicyClient(s.address, "x2w", 25, 89, token="s3cret") as client:  # the right token still works
            assert client.spec["embodiment"] == "x2w"
    finally:
        s.close()


def test_inputs_that_would_give_non_finite_actions_are_refused(server):
    from cotrain.serve import PolicyClient

    rng = np.random.default_rng(3)
    with PolicyClient(server.address, "x2w", 25, 89) as client:
        good = observation(rng)
        cases = {
            "nothing to condition on": ({"images": {}, "state": good["state"], "task": ""}, None),
            "state 3e38": ({**good, "state": np.full(89, 3e38, np.float32)}, None),
            "state inf": ({**good, "state": np.where(np.arange(89) == 4, np.inf, good["state"]).astype(np.float32)}, None),
            "empty image": ({**good, "images": {"head": np.zeros((0, 0, 3), np.uint8)}}, None),
            "NaN prefix": (good, np.full((1, 25), np.nan)),
            "1e300 prefix": (good, np.full((1, 25), 1e300)),
        }
        for name, (obs, prefix) in cases.items():
            with pytest.raises(ValueError, match="policy server:"):
                client(obs, prefix)
        unknown = dict(good, state=np.where(np.arange(89) < 10, np.nan, good["state"]).astype(np.float32))
        assert np.isfinite(client(unknown)).all()  # NaN still means "unknown", as documented


def test_bad_checkpoint_files_are_one_sentence(checkpoint, tmp_path):
    import torch

    from cotrain.policy import CheckpointError, Policy

    def copy(name):
        dst = tmp_path / name
        shutil.copytree(checkpoint, dst)
        return dst

    truncated = copy("truncated")
    weights = truncated / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[:100])
    torch_saved = copy("torch_saved")
    torch.save({"w": torch.zeros(2)}, torch_saved / "model.safetensors")
    beside = copy("beside")
    torch.save({"w": torch.zeros(2)}, beside / "model.pt")
    unknown_kind = copy("unknown_kind")
    config = json.loads((unknown_kind / "config.json").read_text())
    config["model"]["backbone"]["kind"] = "gpt9"
    (unknown_kind / "config.json").write_text(json.dumps(config))
    for folder, fragment in [(truncated, "not a loadable umi2robot checkpoint"), (torch_saved, "not a loadable"),
                             (beside, "model.pt, pickle formats"), (unknown_kind, "unknown backbone kind 'gpt9'")]:
        with pytest.raises(CheckpointError, match=fragment) as caught:
            Policy.load(folder)
        assert "\n" not in str(caught.value)
