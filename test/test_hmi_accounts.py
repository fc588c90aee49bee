"""Accounts of the operator's page (hmi/accounts.py, hmi/accounts_cli.py): roles, hashing,
the accounts file, the lock after wrong passwords, the command line, and the hmi's refusal
to serve an open page beyond loopback."""
from __future__ import annotations

import json
import os
import stat
import subprocess

import pytest
from argon2 import PasswordHasher

from hammer_control.hmi import accounts as acc
from hammer_control.hmi.accounts import AccountsError, AccountStore
from hammer_msgs_py.params_hmi import accounts_file, default_accounts_file
from installed import executable_path, install_env

# Argon2id all the same, on a tiny budget: these tests check the rules, not the cost.
CHEAP = PasswordHasher(time_cost=1, memory_cost=1024, parallelism=1)
NOW = 1_800_000_000.0


def store(tmp_path, name: str = "accounts.json") -> AccountStore:
    return AccountStore(str(tmp_path / "cfg" / name), hasher=CHEAP)


def test_roles_grow_and_estop_is_everyones():
    assert acc.refusal("vic", "viewer", "estop") is None
    assert acc.refusal("vic", "viewer", "watch") is None
    assert acc.refusal("vic", "viewer", "arm") == "refused: arm needs the operator role or above; vic is a viewer"
    for action in ("arm", "disarm", "reset", "program", "strike", "stop", "estop"):
        assert acc.refusal("ops", "operator", action) is None, action
    assert acc.refusal("ops", "operator", "audit") == "refused: audit needs the engineer role; ops is an operator"
    assert acc.refusal("ops", "operator", "parameters") is not None
    assert all(acc.refusal("eng", "engineer", a) is None for a in acc.ACTIONS)
    assert acc.PERMISSIONS["viewer"] < acc.PERMISSIONS["operator"] < acc.PERMISSIONS["engineer"]
    # Every command of the page is an action of the table.
    from hammer_control.hmi.server import COMMANDS

    assert set(acc.COMMAND_ACTIONS) == set(COMMANDS) and set(acc.COMMAND_ACTIONS.values()) <= set(acc.ACTIONS)


def test_the_engineers_form_takes_only_what_a_running_node_takes():
    from hammer_control.hmi.page_model import ENGINEERING_SPECS, parameter_request

    assert parameter_request({"node": "controller", "name": "kp", "value": " 120 "}) == ("controller", {"kp": 120.0})
    assert parameter_request({"node": "planner", "name": "blow_count", "value": "3"}) == ("planner", {"blow_count": 3})
    # Not a number: handed on as typed, so the refusal is the node's own.
    assert parameter_request({"node": "controller", "name": "kp", "value": "high"}) == ("controller", {"kp": "high"})
    for form, reason in (({"node": "plant_sim", "name": "kp", "value": "1"}, "not a node"),
                         ({"node": "planner", "name": "calibration_file", "value": "x"}, "that a running node takes"),
                         ({"node": "controller", "name": "kp", "value": " "}, "blank"),
                         ({"node": "controller", "name": "kp"}, "a parameter change is")):
        with pytest.raises(ValueError, match=reason):
            parameter_request(form)
    assert not any(spec.read_only for specs in ENGINEERING_SPECS.values() for spec in specs.values())


def test_user_names_and_passwords_are_checked():
    assert acc.username_problem("ops-1.day") is None
    assert "empty" in acc.username_problem("")
    assert "at most 32" in acc.username_problem("x" * 33)
    assert "without spaces" in acc.username_problem("an operator")
    assert "without spaces" in acc.username_problem("ops\x1b[2J")
    assert acc.username_problem("anonymous") is not None  # the open page's
    assert "at least 8" in acc.password_problem("short")
    assert "unknown role 'boss'" in acc.role_problem("boss")


def test_the_default_file_is_under_the_users_config_dir(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path))
    assert default_accounts_file() == str(tmp_path / "forging-cell" / "accounts.json")
    monkeypatch.setenv("XDG_CONFIG_HOME", "relative/dir")  # not absolute: ignored, as XDG says
    assert default_accounts_file() == os.path.expanduser("~/.config/forging-cell/accounts.json")
    assert accounts_file({"accounts_file": ""}) == default_accounts_file()
    assert accounts_file({"accounts_file": "/etc/cell/accounts.json"}) == "/etc/cell/accounts.json"


def test_passwords_are_argon2_hashes_in_a_private_file_written_whole(tmp_path):
    s = store(tmp_path)
    assert not s.has_accounts()  # no file yet: no account
    s.add("ops", "operator", "correct horse")
    path = tmp_path / "cfg" / "accounts.json"
    text = path.read_text()
    assert "correct horse" not in text
    data = json.loads(text)
    assert data["version"] == 1 and data["accounts"]["ops"]["password_hash"].startswith("$argon2id$")
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert stat.S_IMODE(path.parent.stat().st_mode) == 0o700
    assert sorted(p.name for p in path.parent.iterdir()) == ["accounts.json", "accounts.json.lock"]  # no temp left
    assert s.authenticate("ops", "correct horse", NOW) == acc.LoginResult(True, "", role="operator")
    assert not s.authenticate("ops", "Correct horse", NOW).ok
    # A wrong name and a wrong password say the same.
    assert s.authenticate("nobody", "correct horse", NOW).reason == s.authenticate("ops", "x" * 9, NOW).reason
    with pytest.raises(AccountsError, match="exists already"):
        s.add("ops", "viewer", "another one")


def test_five_wrong_passwords_in_a_row_lock_the_account_for_300_s(tmp_path):
    s = store(tmp_path)
    s.add("ops", "operator", "correct horse")
    for _ in range(acc.MAX_FAILED_LOGINS - 1):
        assert s.authenticate("ops", "wrong guess", NOW).reason == "wrong user name or password"
    assert s.authenticate("ops", "correct horse", NOW).ok  # a good one in between: the count starts again
    for _ in range(acc.MAX_FAILED_LOGINS - 1):
        assert not s.authenticate("ops", "wrong guess", NOW).ok
    fifth = s.authenticate("ops", "wrong guess", NOW)
    assert fifth.locked_until_s == NOW + acc.LOCKOUT_S == NOW + 300.0
    assert "is now locked until" in fifth.reason and "(300 s from now)" in fifth.reason, fifth.reason
    # Locked: even the right password is refused, with the lock's end; the file keeps it,
    # so a restarted page (a new store on the same file) is locked too.
    later = s.authenticate("ops", "correct horse", NOW + 100.0)
    assert not later.ok and later.locked_until_s == NOW + 300.0 and "(200 s from now)" in later.reason
    again = AccountStore(s.path, hasher=CHEAP)
    assert not again.authenticate("ops", "correct horse", NOW + 299.0).ok
    assert again.authenticate("ops", "correct horse", NOW + 300.0).ok
    # A new password lifts a lock.
    for _ in range(acc.MAX_FAILED_LOGINS):
        again.authenticate("ops", "wrong guess", NOW + 400.0)
    assert not again.authenticate("ops", "correct horse", NOW + 401.0).ok
    again.set_password("ops", "battery staple")
    assert again.authenticate("ops", "battery staple", NOW + 402.0).ok


def test_changes_on_disk_are_seen_and_a_broken_file_is_named(tmp_path):
    s = store(tmp_path)
    s.add("ops", "operator", "correct horse")
    other = AccountStore(s.path, hasher=CHEAP)  # the command line, meanwhile
    other.set_role("ops", "viewer")
    other.add("eng", "engineer", "correct horse")
    assert s.role_of("ops") == "viewer" and s.role_of("eng") == "engineer"
    other.remove("eng")
    assert s.role_of("eng") is None
    # Half-written by hand: the page keeps what it read before and says why.
    path = tmp_path / "cfg" / "accounts.json"
    path.write_text('{"version": 1, "accounts": {"ops": ')
    assert s.role_of("ops") == "viewer" and "not JSON" in s.problem
    with pytest.raises(AccountsError, match="not an accounts file"):
        AccountStore(str(path), hasher=CHEAP)
    path.write_text(json.dumps({"version": 1, "accounts": {"ops": {"role": "boss", "password_hash": "$argon2id$x",
                                                                     "failed_logins": 0, "locked_until_s": 0}}}))
    with pytest.raises(AccountsError, match="unknown role 'boss'"):
        AccountStore(str(path), hasher=CHEAP)


# ------------------------------------------------------------------ the command line
def cli(path, *args: str, password: str | None = None) -> subprocess.CompletedProcess:
    stdin = None if password is None else password + "\n"
    return subprocess.run([executable_path("hammer_control", "hmi_accounts"), "--accounts-file", str(path), *args],
                          env=install_env(), input=stdin if stdin is not None else "", capture_output=True,
                          text=True, timeout=60)


def test_hmi_accounts_manages_the_file_with_clear_errors(tmp_path):
    path = tmp_path / "accounts.json"
    missing = cli(path, "list")
    assert missing.returncode == 1 and "no accounts file at" in missing.stderr, missing
    added = cli(path, "add", "ops", "--role", "operator", "--password-stdin", password="correct horse")
    assert added.returncode == 0 and "added ops (operator)" in added.stdout, added
    again = cli(path, "add", "ops", "--role", "viewer", "--password-stdin", password="correct horse")
    assert again.returncode == 1 and "exists already" in again.stderr, again
    role = cli(path, "add", "vic", "--role", "boss", "--password-stdin", password="correct horse")
    assert role.returncode == 2 and "unknown role 'boss': one of viewer, operator, engineer" in role.stderr, role
    short = cli(path, "add", "vic", "--role", "viewer", "--password-stdin", password="short")
    assert short.returncode == 1 and "at least 8" in short.stderr, short
    # No terminal and no --password-stdin: said so, nothing read from the arguments.
    no_tty = subprocess.run([executable_path("hammer_control", "hmi_accounts"), "--accounts-file", str(path),
                             "reset-password", "ops"], env=install_env(), stdin=subprocess.DEVNULL,
                            capture_output=True, text=True, timeout=60, start_new_session=True)
    assert no_tty.returncode == 1 and "use --password-stdin" in no_tty.stderr, no_tty
    assert cli(path, "set-role", "ops", "engineer").returncode == 0
    assert cli(path, "set-role", "nobody", "viewer").stderr.strip().endswith(f"no user 'nobody' in {path}")
    listed = cli(path, "list")
    assert listed.returncode == 0 and listed.stdout.split() == ["ops", "engineer"], listed
    s = AccountStore(str(path), hasher=CHEAP)
    assert s.authenticate("ops", "correct horse", NOW).role == "engineer"
    assert cli(path, "reset-password", "ops", "--password-stdin", password="battery staple").returncode == 0
    assert s.authenticate("ops", "battery staple", NOW).ok
    assert cli(path, "remove", "ops").returncode == 0 and not s.has_accounts()
    helped = cli(path, "--help")
    assert helped.returncode == 0 and "reset-password" in helped.stdout and "300 s" in helped.stdout


# ------------------------------------------------------------------ the hmi's refusals at start
def run_hmi(*parameters: str) -> subprocess.CompletedProcess:
    argv = [executable_path("hammer_control", "hmi"), "--ros-args"]
    for p in parameters:
        argv += ["-p", p]
    return subprocess.run(argv, env=install_env(), capture_output=True, text=True, timeout=60,
                          stdin=subprocess.DEVNULL)


def test_no_account_and_every_interface_the_hmi_refuses_to_start(tmp_path):
    result = run_hmi("bind_address:=0.0.0.0", f"accounts_file:={tmp_path / 'none.json'}", "port:=0")
    assert result.returncode == 2, result
    assert "refusing to serve the page on 0.0.0.0" in result.stderr, result.stderr
    assert "hmi_accounts add USER --role operator" in result.stderr and str(tmp_path / "none.json") in result.stderr
