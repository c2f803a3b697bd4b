"""The hub probe contacts HF_ENDPOINT through urllib's proxies, and nothing when HF_HUB_OFFLINE."""

import socket
import threading
import urllib.error
import urllib.request

import pytest

from adapt.models import weights


class Probe:
    """Stands in for urllib's opener: records the URLs it is asked for and the proxies in force."""

    def __init__(self):
        self.calls: list[str] = []
        self.proxies: list[dict] = []
        self.outcome: BaseException | None = None

    def build_opener(self, *handlers):
        self.proxies.append(urllib.request.getproxies())
        return self

    def open(self, request, timeout=None):
        self.calls.append(request.full_url)
        if self.outcome is not None:
            raise self.outcome
        return self

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


@pytest.fixture
def probe(monkeypatch):
    fake = Probe()
    monkeypatch.setattr(urllib.request, "build_opener", fake.build_opener)
    for var in ("HF_HUB_OFFLINE", "HF_ENDPOINT", "HTTPS_PROXY", "https_proxy", "NO_PROXY", "no_proxy"):
        monkeypatch.delenv(var, raising=False)
    return fake


@pytest.mark.parametrize("value", ["1", "true", "YES", "on"])
def test_offline_never_connects(probe, monkeypatch, value):
    monkeypatch.setenv("HF_HUB_OFFLINE", value)
    assert weights.hub_reachable() is False
    assert probe.calls == []


@pytest.mark.parametrize(
    ("endpoint", "contacted"),
    [
        (None, "https://huggingface.co"),
        ("https://hf-mirror.example.org", "https://hf-mirror.example.org"),
        ("http://10.0.0.5:8080/", "http://10.0.0.5:8080"),
    ],
)
def test_the_endpoint_is_what_is_contacted(probe, monkeypatch, endpoint, contacted):
    if endpoint:
        monkeypatch.setenv("HF_ENDPOINT", endpoint)
    monkeypatch.setenv("HF_HUB_OFFLINE", "0")
    assert weights.hub_reachable() is True
    assert probe.calls == [contacted]


def test_the_proxy_of_the_environment_carries_the_probe(monkeypatch):
    """A real urllib opener against a one-request proxy on localhost: the probe asks the proxy
    for the endpoint (CONNECT host:443) instead of dialling the hub itself."""
    seen: list[bytes] = []
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)

    def answer():
        conn, _ = server.accept()
        with conn:
            seen.append(conn.recv(4096).split(b"\r\n")[0])
            conn.sendall(b"HTTP/1.1 502 Bad Gateway\r\nContent-Length: 0\r\n\r\n")

    thread = threading.Thread(target=answer, daemon=True)
    thread.start()
    for var in ("HF_HUB_OFFLINE", "NO_PROXY", "no_proxy", "https_proxy"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("HF_ENDPOINT", "https://hf-mirror.example.org")
    monkeypatch.setenv("HTTPS_PROXY", f"http://127.0.0.1:{server.getsockname()[1]}")
    try:
        weights.hub_reachable(timeout=5)
        thread.join(5)
    finally:
        server.close()
    assert len(seen) == 1 and seen[0].startswith(b"CONNECT hf-mirror.example.org:443 HTTP/")


@pytest.mark.parametrize(
    ("outcome", "reachable"),
    [
        (urllib.error.URLError("no route"), False),
        (TimeoutError("timed out"), False),
        (urllib.error.HTTPError("https://huggingface.co", 403, "Forbidden", {}, None), True),
    ],
)
def test_failures_and_error_statuses(probe, outcome, reachable):
    probe.outcome = outcome
    assert weights.hub_reachable() is reachable
    assert len(probe.calls) == 1


def test_the_download_goes_to_the_endpoint(monkeypatch):
    import huggingface_hub

    seen = {}
    monkeypatch.setenv("HF_ENDPOINT", "https://hf-mirror.example.org")
    monkeypatch.setattr(huggingface_hub, "hf_hub_download", lambda repo, filename, endpoint=None: seen.update(repo=repo, endpoint=endpoint) or "/x")
    assert weights.download_timm_file({"hf_hub_id": "timm/vit_small_patch16_224.dino"}) == "/x"
    assert seen == {"repo": "timm/vit_small_patch16_224.dino", "endpoint": "https://hf-mirror.example.org"}
