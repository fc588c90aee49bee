"""Who may drive the hammer from the operator's page: roles, accounts and the log-in rules.

Three roles, each allowed what the one before it is and more: a *viewer* watches (the page,
the jobs); an *operator* also arms, disarms, resets the estop, sets the blow program,
strikes and stops; an *engineer* also sets the controller's and the planner's parameters
and reads the audit trail. ESTOP is every logged-in role's: stopping is never a privilege.

Accounts live in one JSON file (the hmi parameter ``accounts_file``; ``hmi_accounts``
manages it), written atomically with mode 0600, each password as an Argon2id hash
(argon2-cffi). Failed log-ins are counted in the file, so a restart does not undo a lock:
after MAX_FAILED_LOGINS in a row the account is locked for LOCKOUT_S. Plain Python: no
rclpy, no web server (docs/HMI.md, "Accounts and roles").
"""
from __future__ import annotations

import contextlib
import fcntl
import json
import math
import os
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError, VerifyMismatchError

VIEWER, OPERATOR, ENGINEER = "viewer", "operator", "engineer"
ROLES = (VIEWER, OPERATOR, ENGINEER)  # each may do what the ones before it may
# What each role adds to the one before it. "program" is the page's blow-program form;
# "parameters" any controller or planner parameter; "audit" reading the audit trail.
_ROLE_ADDS = {
    VIEWER: ("watch", "estop"),
    OPERATOR: ("arm", "disarm", "reset", "program", "strike", "stop"),
    ENGINEER: ("parameters", "audit"),
}
PERMISSIONS: dict[str, frozenset[str]] = {}
_granted: set[str] = set()
for _role in ROLES:
    _granted |= set(_ROLE_ADDS[_role])
    PERMISSIONS[_role] = frozenset(_granted)
ACTIONS = tuple(a for role in ROLES for a in _ROLE_ADDS[role])
# The page's commands (hmi/server.py COMMANDS) and the action each one is.
COMMAND_ACTIONS = {"arm": "arm", "disarm": "disarm", "estop": "estop", "reset": "reset",
                   "strike": "strike", "stop": "stop", "planner": "program",
                   "parameters": "parameters"}

# Five wrong passwords in a row is more than a person mistyping, far fewer than guessing
# needs; five minutes is long enough to make guessing hopeless (at most one a minute) and
# short enough that an operator locked out by a colleague's typos is not stopped for long.
MAX_FAILED_LOGINS = 5
LOCKOUT_S = 300.0
USERNAME_MAX_CHARS = 32  # fits the page's header and an audit entry's "hmi:<user>"
PASSWORD_MIN_CHARS = 8
PASSWORD_MAX_CHARS = 1024  # hashing a megabyte per guess would be a way to load the pulpit
# The user an open page (loopback, no account) records its commands under: no account
# may take this name. The open page may do what it did before there were accounts: all
# its buttons, not the engineer's audit trail.
ANONYMOUS = "anonymous"
OPEN_PAGE_ROLE = OPERATOR
FILE_VERSION = 1


class AccountsError(Exception):
    """A refused account operation or an unreadable accounts file; the text says why."""


def minimum_role(action: str) -> str:
    """The first role that may do ``action``."""
    for role in ROLES:
        if action in PERMISSIONS[role]:
            return role
    raise ValueError(f"unknown action {action!r}")


def refusal(user: str, role: str, action: str) -> str | None:
    """Why ``user`` with ``role`` may not do ``action`` (None: they may)."""
    if action in PERMISSIONS.get(role, frozenset()):
        return None
    needed = minimum_role(action)
    above = "" if needed == ROLES[-1] else " or above"
    return f"refused: {action} needs the {needed} role{above}; {user} is {_article(role)} {role}"


def _article(word: str) -> str:
    return "an" if word[:1] in "aeiou" else "a"


def username_problem(name: object) -> str | None:
    """Why ``name`` is not a user name (None: it is one)."""
    if not isinstance(name, str):
        return "a user name is text"
    if not name:
        return "a user name must not be empty"
    if len(name) > USERNAME_MAX_CHARS:
        return f"a user name has at most {USERNAME_MAX_CHARS} characters ({len(name)} given)"
    if not name.isprintable() or any(c.isspace() for c in name):
        return "a user name is printable characters without spaces"
    if name == ANONYMOUS:
        return f"{ANONYMOUS!r} is what the open page records its commands under"
    return None


def password_problem(password: object) -> str | None:
    """Why ``password`` cannot be set (None: it can)."""
    if not isinstance(password, str):
        return "a password is text"
    if len(password) < PASSWORD_MIN_CHARS:
        return f"a password has at least {PASSWORD_MIN_CHARS} characters"
    if len(password) > PASSWORD_MAX_CHARS:
        return f"a password has at most {PASSWORD_MAX_CHARS} characters"
    return None


def role_problem(role: object) -> str | None:
    if role not in ROLES:
        return f"unknown role {role!r}: one of {', '.join(ROLES)}"
    return None


@dataclass
class Account:
    username: str
    role: str
    password_hash: str
    failed_logins: int = 0  # wrong passwords since the last good one or the last lock
    locked_until_s: float = 0.0  # wall clock (s since the epoch): it outlives a restart

    def locked(self, now_s: float) -> bool:
        return now_s < self.locked_until_s

    def to_json(self) -> dict[str, Any]:
        return {"role": self.role, "password_hash": self.password_hash,
                "failed_logins": self.failed_logins, "locked_until_s": self.locked_until_s}


@dataclass(frozen=True)
class LoginResult:
    ok: bool
    reason: str  # what the page shows ("" when ok)
    role: str | None = None
    locked_until_s: float | None = None  # set when the account is (now) locked


def clock_text(stamp_s: float) -> str:
    """A wall-clock time for the user: local time of day (and date), to the second."""
    return time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(stamp_s))


def lock_text(locked_until_s: float, now_s: float) -> str:
    return (f"locked until {clock_text(locked_until_s)} ({math.ceil(locked_until_s - now_s)} s from now), "
            f"after {MAX_FAILED_LOGINS} wrong passwords in a row")


def _parse_account(name: object, entry: object, path: str) -> Account:
    where = f"{path}: account {name!r}"
    problem = username_problem(name)
    if problem:
        raise AccountsError(f"{where}: {problem}")
    if not isinstance(entry, dict) or set(entry) != {"role", "password_hash", "failed_logins",
                                                     "locked_until_s"}:
        raise AccountsError(f"{where}: expected an object with role, password_hash, failed_logins, "
                            "locked_until_s")
    problem = role_problem(entry["role"])
    if problem:
        raise AccountsError(f"{where}: {problem}")
    password_hash, failed, locked = entry["password_hash"], entry["failed_logins"], entry["locked_until_s"]
    if not isinstance(password_hash, str) or not password_hash.startswith("$argon2"):
        raise AccountsError(f"{where}: password_hash is not an Argon2 hash")
    if isinstance(failed, bool) or not isinstance(failed, int) or failed < 0:
        raise AccountsError(f"{where}: failed_logins must be a whole number >= 0")
    if isinstance(locked, bool) or not isinstance(locked, (int, float)) or not math.isfinite(locked):
        raise AccountsError(f"{where}: locked_until_s must be a number")
    assert isinstance(name, str)  # username_problem refused anything else
    return Account(name, entry["role"], password_hash, failed, float(locked))


def read_accounts(path: str) -> dict[str, Account]:
    """The accounts in ``path`` ({} when it does not exist); AccountsError when it cannot be
    read or is not an accounts file."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        return {}
    except (OSError, UnicodeDecodeError) as err:
        raise AccountsError(f"{path}: cannot read the accounts file: {err}") from None
    try:
        data = json.loads(text)
    except ValueError as err:
        raise AccountsError(f"{path}: not an accounts file (not JSON: {err})") from None
    if not isinstance(data, dict) or data.get("version") != FILE_VERSION or not isinstance(
            data.get("accounts"), dict) or set(data) != {"version", "accounts"}:
        raise AccountsError(f"{path}: not an accounts file (expected "
                            f'{{"version": {FILE_VERSION}, "accounts": {{...}}}})')
    return {name: _parse_account(name, entry, path) for name, entry in data["accounts"].items()}


def write_accounts(path: str, accounts: dict[str, Account]) -> None:
    """Replace ``path`` with ``accounts`` atomically (a reader sees the old file or the new
    one, never half of one), mode 0600 (the hashes are nobody else's to read); its folder
    is made, mode 0700, when missing."""
    target = Path(path)
    target.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
    data = {"version": FILE_VERSION,
            "accounts": {name: accounts[name].to_json() for name in sorted(accounts)}}
    fd, temporary = tempfile.mkstemp(prefix=f".{target.name}.", dir=target.parent)  # mode 0600
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as out:
            json.dump(data, out, indent=1)
            out.write("\n")
            out.flush()
            os.fsync(out.fileno())
        os.chmod(temporary, 0o600)
        os.replace(temporary, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(temporary)
        raise
    with contextlib.suppress(OSError):  # the rename itself on disk (not every file system can)
        directory = os.open(target.parent, os.O_RDONLY)
        try:
            os.fsync(directory)
        finally:
            os.close(directory)


class AccountStore:
    """The accounts file, read again whenever it changed on disk (``hmi_accounts`` may edit
    it while the page runs), changed under an exclusive lock on ``<file>.lock`` so that the
    page and the command line never overwrite each other's changes.

    ``hasher``: the Argon2 parameters for new hashes (argon2-cffi's defaults, RFC 9106's
    low-memory profile, unless a test asks for cheaper ones); a hash made with others is
    verified by its own and renewed at the next good log-in.
    """

    def __init__(self, path: str, hasher: PasswordHasher | None = None) -> None:
        self.path = path
        self._hasher = hasher if hasher is not None else PasswordHasher()
        self._accounts: dict[str, Account] = {}
        self._seen: tuple[int, int, int] | None = None  # (inode, size, mtime_ns) read
        self._lock = threading.Lock()
        self._dummy_hash: str | None = None
        self.problem: str | None = None  # why the file, changed, could not be read again
        self.reload()

    # ------------------------------------------------------------------ reading
    def _stat(self) -> tuple[int, int, int] | None:
        try:
            st = os.stat(self.path)
        except FileNotFoundError:
            return None
        return st.st_ino, st.st_size, st.st_mtime_ns

    def reload(self) -> None:
        """Read the file again if it changed since it was last read (AccountsError if it is
        no accounts file: the accounts read before stay)."""
        with self._lock:
            seen = self._stat()
            if seen is not None and seen == self._seen:
                return
            self._accounts = read_accounts(self.path) if seen is not None else {}
            self._seen = seen

    def _refresh(self) -> None:
        """Read the file again if it changed; a file that is no accounts file (someone's
        editor half-way) leaves the accounts read before, and :attr:`problem` says why."""
        try:
            self.reload()
            self.problem = None
        except AccountsError as err:
            self.problem = str(err)
            self._seen = self._stat()  # not read again until it changes again

    def accounts(self) -> list[Account]:
        self._refresh()
        return [self._accounts[name] for name in sorted(self._accounts)]

    def has_accounts(self) -> bool:
        self._refresh()
        return bool(self._accounts)

    def role_of(self, username: str) -> str | None:
        """The user's role now (None: no such account, say removed meanwhile)."""
        self._refresh()
        account = self._accounts.get(username)
        return None if account is None else account.role

    # ------------------------------------------------------------------ changing
    @contextlib.contextmanager
    def _changing(self) -> Iterator[dict[str, Account]]:
        """The accounts as the file holds them now, written back at the end, under the lock."""
        Path(self.path).parent.mkdir(mode=0o700, parents=True, exist_ok=True)
        with open(f"{self.path}.lock", "a") as lock_file:
            fcntl.flock(lock_file, fcntl.LOCK_EX)
            try:
                with self._lock:
                    accounts = read_accounts(self.path)
                    yield accounts
                    write_accounts(self.path, accounts)
                    self._accounts, self._seen = accounts, self._stat()
            finally:
                fcntl.flock(lock_file, fcntl.LOCK_UN)

    def add(self, username: str, role: str, password: str) -> None:
        problem = username_problem(username) or role_problem(role) or password_problem(password)
        if problem:
            raise AccountsError(problem)
        password_hash = self._hasher.hash(password)
        with self._changing() as accounts:
            if username in accounts:
                raise AccountsError(f"user {username!r} exists already (set-role or reset-password "
                                    "change it)")
            accounts[username] = Account(username, role, password_hash)

    def _existing(self, accounts: dict[str, Account], username: str) -> Account:
        account = accounts.get(username)
        if account is None:
            raise AccountsError(f"no user {username!r} in {self.path}")
        return account

    def remove(self, username: str) -> None:
        with self._changing() as accounts:
            self._existing(accounts, username)
            del accounts[username]

    def set_role(self, username: str, role: str) -> None:
        problem = role_problem(role)
        if problem:
            raise AccountsError(problem)
        with self._changing() as accounts:
            self._existing(accounts, username).role = role

    def set_password(self, username: str, password: str) -> None:
        """A new password; it also lifts a lock (the user has proved who they are another way)."""
        problem = password_problem(password)
        if problem:
            raise AccountsError(problem)
        password_hash = self._hasher.hash(password)
        with self._changing() as accounts:
            account = self._existing(accounts, username)
            account.password_hash, account.failed_logins, account.locked_until_s = password_hash, 0, 0.0

    # ------------------------------------------------------------------ logging in
    def authenticate(self, username: str, password: str, now_s: float | None = None) -> LoginResult:
        """Check a log-in (slow on purpose: an Argon2 verification; run it off the web loop).

        A wrong name and a wrong password get the same answer and take the same time; a
        locked account is told so, with the lock's end, whatever the password.
        """
        now_s = time.time() if now_s is None else now_s
        wrong = "wrong user name or password"
        if username_problem(username) or not isinstance(password, str) or len(password) > PASSWORD_MAX_CHARS:
            return LoginResult(False, wrong)
        self._refresh()
        account = self._accounts.get(username)
        if account is None:
            self._verify(self._dummy(), password)
            return LoginResult(False, wrong)
        if account.locked(now_s):
            return LoginResult(False, f"account {username!r} is {lock_text(account.locked_until_s, now_s)}",
                               locked_until_s=account.locked_until_s)
        good = self._verify(account.password_hash, password)
        with self._changing() as accounts:
            account = self._existing(accounts, username)  # as the file holds it now
            if account.locked(now_s):  # another process locked it meanwhile
                return LoginResult(False, f"account {username!r} is {lock_text(account.locked_until_s, now_s)}",
                                   locked_until_s=account.locked_until_s)
            if good:
                account.failed_logins, account.locked_until_s = 0, 0.0
                if self._hasher.check_needs_rehash(account.password_hash):
                    account.password_hash = self._hasher.hash(password)
                return LoginResult(True, "", role=account.role)
            account.failed_logins += 1
            if account.failed_logins < MAX_FAILED_LOGINS:
                return LoginResult(False, wrong)
            account.failed_logins, account.locked_until_s = 0, now_s + LOCKOUT_S
            return LoginResult(False, f"{wrong}: account {username!r} is now "
                               f"{lock_text(account.locked_until_s, now_s)}",
                               locked_until_s=account.locked_until_s)

    def _verify(self, password_hash: str, password: str) -> bool:
        try:
            return self._hasher.verify(password_hash, password)
        except (VerifyMismatchError, VerificationError, InvalidHashError):
            return False

    def _dummy(self) -> str:
        """A hash no password is checked against for real: an unknown user costs a log-in
        as much time as a known one, so the time does not tell which names exist."""
        if self._dummy_hash is None:
            self._dummy_hash = self._hasher.hash(os.urandom(16).hex())
        return self._dummy_hash
