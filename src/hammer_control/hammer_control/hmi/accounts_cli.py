"""``hmi_accounts``: who may log in to the operator's page, managed from the command line.

    hmi_accounts add USER --role ROLE      a new account (the password asked twice)
    hmi_accounts remove USER
    hmi_accounts set-role USER ROLE
    hmi_accounts reset-password USER       a new password (it also lifts a lock)
    hmi_accounts list

Passwords are read from the terminal (getpass, twice, and they must match), never from the
command line, where other users' ``ps`` and the shell's history would show them; scripts
and tests give one line on standard input with ``--password-stdin``. A running page reads
the file again when it changes: no restart. Exit status 0 done, 1 refused (the reason on
stderr), 2 a usage error.
"""
from __future__ import annotations

import argparse
import getpass
import os
import sys
import time
from typing import Sequence

from hammer_msgs_py.params_hmi import default_accounts_file

from hammer_control.hmi.accounts import (
    LOCKOUT_S, MAX_FAILED_LOGINS, ROLES, AccountsError, AccountStore, clock_text, password_problem,
    read_accounts, role_problem)

DONE, REFUSED, USAGE = 0, 1, 2


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hmi_accounts",
        description="Accounts of the operator's page (docs/HMI.md): roles "
                    f"{', '.join(ROLES)} (viewer watches; operator also arms, sets programs and "
                    "strikes; engineer also sets parameters and reads the audit trail; ESTOP is "
                    f"everyone's). {MAX_FAILED_LOGINS} wrong passwords in a row lock an account for "
                    f"{LOCKOUT_S:.0f} s.")
    parser.add_argument("--accounts-file", default=None,
                        help=f"the accounts file (default: the hmi's, {default_accounts_file()})")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    add = commands.add_parser("add", help="add an account")
    add.add_argument("user")
    add.add_argument("--role", required=True, help=f"one of {', '.join(ROLES)}")
    remove = commands.add_parser("remove", help="remove an account (its sessions end)")
    remove.add_argument("user")
    set_role = commands.add_parser("set-role", help="give an account another role")
    set_role.add_argument("user")
    set_role.add_argument("role", help=f"one of {', '.join(ROLES)}")
    reset = commands.add_parser("reset-password", help="set a new password (it also lifts a lock)")
    reset.add_argument("user")
    for sub in (add, reset):
        sub.add_argument("--password-stdin", action="store_true",
                         help="read the password as one line of standard input (scripts, tests)")
    commands.add_parser("list", help="list the accounts, their roles and locks")
    return parser


def read_password(from_stdin: bool) -> str:
    """The new password: one line of standard input, or typed twice on the terminal."""
    if from_stdin:
        line = sys.stdin.readline()
        if not line:
            raise AccountsError("--password-stdin: standard input is empty")
        return line.rstrip("\r\n")
    try:
        with open("/dev/tty"):  # getpass would fall back to echoing standard input
            pass
    except OSError:
        raise AccountsError("no terminal to read the password from (use --password-stdin)") from None
    try:
        first = getpass.getpass("new password: ")
        second = getpass.getpass("the same again: ")
    except EOFError:
        raise AccountsError("no terminal to read the password from (use --password-stdin)") from None
    if first != second:
        raise AccountsError("the two passwords differ; nothing changed")
    return first


def _list(path: str) -> int:
    if not os.path.exists(path):
        raise AccountsError(f"no accounts file at {path} (hmi_accounts add USER --role ROLE creates it)")
    accounts = read_accounts(path)
    if not accounts:
        raise AccountsError(f"no account in {path} (hmi_accounts add USER --role ROLE creates one)")
    now_s = time.time()
    width = max(len(name) for name in accounts)
    for name in sorted(accounts):
        account = accounts[name]
        state = (f"locked until {clock_text(account.locked_until_s)}" if account.locked(now_s)
                 else f"{account.failed_logins} wrong password(s) since the last log-in"
                 if account.failed_logins else "")
        print(f"{name:<{width}}  {account.role:<8}  {state}".rstrip())
    return DONE


def run(args: argparse.Namespace) -> int:
    path = args.accounts_file or default_accounts_file()
    if args.command == "list":
        return _list(path)
    if args.command != "add" and not os.path.exists(path):
        raise AccountsError(f"no accounts file at {path} (hmi_accounts add USER --role ROLE creates it)")
    store = AccountStore(path)
    if args.command == "add":
        if args.user in {a.username for a in store.accounts()}:
            raise AccountsError(f"user {args.user!r} exists already (set-role or reset-password change it)")
        password = read_password(args.password_stdin)
        problem = password_problem(password)
        if problem:
            raise AccountsError(problem)
        store.add(args.user, args.role, password)
        print(f"added {args.user} ({args.role}) to {path}")
    elif args.command == "remove":
        store.remove(args.user)
        print(f"removed {args.user} from {path}")
    elif args.command == "set-role":
        store.set_role(args.user, args.role)
        print(f"{args.user} is now {args.role}")
    else:  # reset-password
        if args.user not in {a.username for a in store.accounts()}:
            raise AccountsError(f"no user {args.user!r} in {path}")
        store.set_password(args.user, read_password(args.password_stdin))
        print(f"new password set for {args.user}")
    return DONE


def main(argv: Sequence[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    role = getattr(args, "role", None)
    if role is not None and role_problem(role):  # a usage error, as argparse's own
        parser.print_usage(sys.stderr)
        print(f"hmi_accounts: {role_problem(role)}", file=sys.stderr)
        return USAGE
    try:
        return run(args)
    except AccountsError as err:
        print(f"hmi_accounts: {err}", file=sys.stderr)
        return REFUSED
    except OSError as err:  # the folder not writable, the disk full
        print(f"hmi_accounts: {err}", file=sys.stderr)
        return REFUSED


if __name__ == "__main__":
    sys.exit(main())
