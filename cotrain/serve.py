"""Policy server and client over TCP (cotrain/wire.py's format), so the policy can run on a GPU box
while the robot loop runs elsewhere.

    server = PolicyServer(Policy.load(ckpt), host="127.0.0.1", port=0); server.start()
    client = PolicyClient(server.address, embodiment="x2w", action_dim=25, state_dim=89)
    chunk = client(observation, prefix)        # the same call as a local Policy

Conversation: the client says `hello` (token, embodiment, dims) and gets `ready` (the policy's
spec) or an error naming the mismatch; then `infer` → `actions`. A malformed message is answered
with an `error` and the connection keeps serving; a frame that breaks the stream (bad magic,
over the size limit) is answered and that connection closed; the server keeps serving others.
The server binds to loopback unless told otherwise and then requires an access token.
Before a connection's hello succeeds, frames are limited to 64 KiB (so unauthenticated peers cost
little memory or CPU); a wrong token is answered after a delay growing with each try, a connection
is closed after 3 wrong tokens, and an address with 20 wrong tokens in a minute is refused until
the minute has passed.
"""

from __future__ import annotations

import hmac
import ipaddress
import socket
import socketserver
import threading
import time
from collections import defaultdict, deque

import numpy as np

from cotrain import wire
from cotrain.data import CAMERA_SLOTS

PRE_AUTH_MAX_BYTES = 64 * 2**10  # a hello is a few hundred bytes
HELLO_TRIES_PER_CONNECTION = 3
HELLO_FAILURES_PER_ADDRESS = 20  # per HELLO_WINDOW_S
HELLO_WINDOW_S = 60.0
HELLO_DELAY_S = 0.25  # times the connection's failures so far


class AuthError(wire.MessageError):
    """A hello with a wrong token (or from an address that has tried too often)."""


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class _Handler(socketserver.BaseRequestHandler):
    server: "_TCPServer"

    def handle(self) -> None:
        sock, owner = self.request, self.server.owner
        sock.settimeout(owner.idle_timeout_s)
        greeted, failed_hellos = False, 0
        while True:
            try:
                message = wire.receive(sock, owner.max_bytes if greeted else PRE_AUTH_MAX_BYTES)
            except wire.MessageError as e:
                owner.errors += 1
                self._reply(wire.encode("error", message=str(e)))
                if e.fatal:
                    return
                continue
            except OSError:  # timeout, reset: drop this connection only
                return
            if message is None:
                return
            header, arrays = message
            try:
                if header["type"] == "hello":
                    reply = owner.hello(header, self.client_address[0])
                    greeted = True
                elif header["type"] == "ping":
                    reply = wire.encode("pong")
                elif not greeted:
                    raise wire.MessageError("say hello (with the access token and embodiment) first")
                elif header["type"] == "infer":
                    reply = owner.infer(header, arrays)
                else:
                    raise wire.MessageError(f"unknown message type {header['type']!r}")
            except AuthError as e:
                owner.errors += 1
                failed_hellos += 1
                time.sleep(HELLO_DELAY_S * failed_hellos)  # guessing costs the guesser time
                if not self._reply(wire.encode("error", message=str(e))) or failed_hellos >= HELLO_TRIES_PER_CONNECTION:
                    return
                continue
            except (wire.MessageError, ValueError, KeyError, TypeError) as e:
                owner.errors += 1
                reply = wire.encode("error", message=str(e))
            except Exception as e:  # noqa: BLE001 - a request the checks missed must not take the connection down
                owner.errors += 1
                reply = wire.encode("error", message=f"the request could not be served ({type(e).__name__})")
            if not self._reply(reply):
                return

    def _reply(self, data: bytes) -> bool:
        try:
            self.request.sendall(data)
            return True
        except OSError:
            return False


class _TCPServer(socketserver.ThreadingTCPServer):
    daemon_threads = True
    allow_reuse_address = True


class PolicyServer:
    def __init__(self, policy, host: str = "127.0.0.1", port: int = 8765, token: str | None = None,
                 max_bytes: int = wire.DEFAULT_MAX_BYTES, idle_timeout_s: float = 300.0):
        if not is_loopback(host) and not token:
            raise ValueError(f"serving on {host} (not loopback) needs an access token (--token or UMI2ROBOT_TOKEN)")
        self.policy, self.token, self.max_bytes, self.idle_timeout_s = policy, token, max_bytes, idle_timeout_s
        self.lock = threading.Lock()  # one inference at a time on the model
        self.requests = 0
        self.errors = 0
        self._token = token.encode("utf-8") if token else None
        self._failures: dict[str, deque] = defaultdict(deque)  # address → times of wrong tokens
        self._failures_lock = threading.Lock()
        self._server = _TCPServer((host, port), _Handler)
        self._server.owner = self
        self._thread: threading.Thread | None = None

    @property
    def address(self) -> tuple[str, int]:
        return self._server.server_address[:2]

    def start(self) -> "PolicyServer":
        self._thread = threading.Thread(target=self._server.serve_forever, daemon=True)
        self._thread.start()
        return self

    def serve_forever(self) -> None:
        self._server.serve_forever()

    def close(self) -> None:
        self._server.shutdown()
        self._server.server_close()

    def _check_token(self, header: dict, address: str) -> None:
        if self._token is None:
            return
        with self._failures_lock:
            recent = self._failures[address]
            while recent and recent[0] < time.monotonic() - HELLO_WINDOW_S:
                recent.popleft()
            if len(recent) >= HELLO_FAILURES_PER_ADDRESS:
                raise AuthError(f"too many wrong tokens from {address}; try again in a minute")
        token = header.get("token", "")
        given = token.encode("utf-8") if isinstance(token, str) else b""  # as bytes: any Unicode token compares
        if not hmac.compare_digest(given, self._token):
            with self._failures_lock:
                self._failures[address].append(time.monotonic())
            raise AuthError("wrong or missing access token")

    def hello(self, header: dict, address: str = "local") -> bytes:
        self._check_token(header, address)
        spec = self.policy.spec
        theirs = (header.get("embodiment"), header.get("action_dim"), header.get("state_dim"))
        ours = (spec.embodiment, spec.action_dim, spec.state_dim)
        if theirs != ours:
            raise wire.MessageError(f"embodiment mismatch: the client is {theirs[0]!r} (action {theirs[1]}, state "
                                    f"{theirs[2]}), the checkpoint is {ours[0]!r} (action {ours[1]}, state {ours[2]})")
        return wire.encode("ready", spec=spec.to_dict())

    def infer(self, header: dict, arrays: dict[str, np.ndarray]) -> bytes:
        if "state" not in arrays:
            raise wire.MessageError("infer needs a 'state' array")
        images = {}
        for name, value in arrays.items():
            if name.startswith("images."):
                slot = name.split(".", 1)[1]
                if slot not in CAMERA_SLOTS:  # a known slot the policy was not trained on is sent and not read
                    raise wire.MessageError(f"unknown camera {slot!r}; the slots are {list(CAMERA_SLOTS)}")
                if max(value.shape, default=0) > 4096:  # the format itself is the policy's to check
                    raise wire.MessageError(f"camera {slot}: {value.shape} is larger than 4096 px")
                images[slot] = value
        observation = {"images": images, "state": arrays["state"], "task": str(header.get("task", ""))[:1000]}
        prefix = arrays.get("prefix")
        start = time.perf_counter()
        with self.lock:
            chunk = self.policy(observation, prefix)  # checks its inputs and never returns non-finite actions
        self.requests += 1
        return wire.encode("actions", {"actions": np.asarray(chunk, np.float64)},
                           inference_s=time.perf_counter() - start)


class PolicyClient:
    """Callable like a local policy: `client(observation, prefix) → (K, A)`."""

    def __init__(self, address: tuple[str, int], embodiment: str, action_dim: int, state_dim: int,
                 token: str | None = None, timeout_s: float = 30.0):
        self.sock = socket.create_connection(address, timeout=timeout_s)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        header, _ = self._call(wire.encode("hello", token=token or "", embodiment=embodiment,
                                           action_dim=action_dim, state_dim=state_dim))
        self.spec = header["spec"]

    def _call(self, data: bytes) -> tuple[dict, dict]:
        self.sock.sendall(data)
        message = wire.receive(self.sock, 1 << 30)
        if message is None:
            raise ConnectionError("the policy server closed the connection")
        header, arrays = message
        if header["type"] == "error":
            raise ValueError(f"policy server: {header.get('message')}")
        return header, arrays

    def __call__(self, observation: dict, prefix: np.ndarray | None = None) -> np.ndarray:
        arrays = {"state": np.asarray(observation["state"], np.float32)}
        for slot, img in observation.get("images", {}).items():
            arrays[f"images.{slot}"] = np.asarray(img, np.uint8)
        if prefix is not None and len(prefix):
            arrays["prefix"] = np.asarray(prefix, np.float64)
        _, out = self._call(wire.encode("infer", arrays, task=observation.get("task", "")))
        return out["actions"]

    def close(self) -> None:
        self.sock.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
