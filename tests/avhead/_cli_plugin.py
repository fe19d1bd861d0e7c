"""A command module as a third-party package would register it (used by test_cli)."""

import argparse


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser("hello", help="a registered test command")
    parser.set_defaults(func=lambda args: 7)
    return parser
