"""Start-up rules of the doors: binding, TLS flags, the auth file, and ``mipexo serve``'s one-line refusals."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from console.security import AuthFileError, Role, Security, SecurityError, load_auth_file



def test_binding_rules():
    with pytest.raises(SecurityError, match="--no-auth is allowed only on loopback"):
        Security.create(host="0.0.0.0", no_auth=True, insecure=True)
    with pytest.raises(SecurityError, match="--tls-cert and --tls-key, or --insecure"):
        Security.create(host="0.0.0.0")
    with pytest.raises(SecurityError, match="--tls-cert and --tls-key go together"):
        Security.create(tls_cert="x.pem")
    with pytest.raises(SecurityError, match="no such file"):
        Security.create(tls_cert="/nonexistent.pem", tls_key="/nonexistent.key")
    with pytest.raises(SecurityError, match="--allow-origin"):
        Security.create(allow_origins=("evil.example",))
    s = Security.create(host="0.0.0.0", insecure=True, ports=(8000,))
    assert s.auth and s.host_ok("127.0.0.1:8000")
    assert Security.create(no_auth=True).tokens is None


@pytest.mark.parametrize(
    "text,msg",
    [
        (None, "no such file"),
        ("tokens = 3", r"needs a \[tokens\] table"),
        ("[tokens]\noperator = 'short'", "at least 16 characters"),
        ("[tokens]\noperator = 'aaaaaaaaaaaaaaaaaaaa'\nobserver = 'aaaaaaaaaaaaaaaaaaaa'", "must differ"),
        ("[tokens]\noperator = 'aaaaaaaaaaaaaaaaaaaa'\nadmin = 'bbbbbbbbbbbbbbbbbbbbbb'", "unknown key"),
        ("[tokens\n", "not valid TOML"),
    ],
)
def test_auth_file_errors_are_one_line(tmp_path, text, msg):
    p = tmp_path / "auth.toml"
    if text is not None:
        p.write_text(text)
        p.chmod(0o600)
    with pytest.raises(AuthFileError, match=msg) as exc:
        load_auth_file(p)
    assert "\n" not in str(exc.value)


def test_auth_file_tokens(tmp_path):
    p = tmp_path / "auth.toml"
    p.write_text('[tokens]\noperator = "operator-token-0123456789"\nobserver = "observer-token-0123456789"\n')
    p.chmod(0o600)
    t = load_auth_file(p)
    assert t.role_of("operator-token-0123456789") is Role.OPERATOR
    assert t.role_of("observer-token-0123456789") is Role.OBSERVER
    assert t.role_of("operator-token-012345678") is None and t.role_of("") is None
    s = Security.create(auth_file=str(p))
    assert s.tokens == t


@pytest.mark.parametrize(
    "argv,msg",
    [
        (["--host", "0.0.0.0"], "give --tls-cert and --tls-key, or --insecure"),
        (["--host", "0.0.0.0", "--no-auth", "--insecure"], "--no-auth is allowed only on loopback"),
        (["--auth-file", "/nonexistent/auth.toml"], "no such file"),
        (["--plant", "warp-drive"], "--plant warp-drive: unknown plant"),
        (["--recordings", "/proc/mipexo-recordings"], "--recordings /proc/mipexo-recordings: cannot write there"),
        (["--plant", "can", "--can-interface", "remote", "--can-channel", "ws://127.0.0.1:9/"], "nothing answers at 127.0.0.1:9"),
        (["--api-port", "18123", "--viser-port", "18123"], "different ports"),
    ],
)
def test_serve_refuses_bad_settings_in_one_line_before_any_url(argv, msg):
    r = subprocess.run([sys.executable, "-m", "console", "serve", *argv], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "http://" not in r.stdout and "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and msg in lines[0] and lines[0].startswith("mipexo serve: "), r.stderr


def test_serve_refuses_a_port_in_use():
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        r = subprocess.run([sys.executable, "-m", "console", "serve", "--api-port", str(port)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stderr.strip() == f"mipexo serve: --api-port {port}: port {port} on 127.0.0.1 is in use (another console? choose another --api-port)"


def test_replay_without_a_display_says_so_and_binds_loopback(tmp_path):
    from console.commands.replay import viewer_command

    f = tmp_path / "t.rrd"
    import rerun as rr

    rec = rr.RecordingStream("mipexo-test")
    rec.save(str(f))
    rec.log("x", rr.Scalars([1.0]))
    rec.flush()
    del rec
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    r = subprocess.run([sys.executable, "-m", "console", "replay", str(f)], capture_output=True, text=True, timeout=60, env=env)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip().startswith("mipexo replay: no display for the native viewer") and "--web" in r.stderr
    cmd = viewer_command(str(f), web=False)
    assert cmd[1:3] == ["--bind", "127.0.0.1"]
