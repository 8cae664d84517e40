"""``graspdb token add|list|remove``: the token file of ``graspdb serve --tokens``."""

from __future__ import annotations

from pathlib import Path

import click

tokens_option = click.option(
    "--tokens",
    "tokens",
    required=True,
    type=click.Path(dir_okay=False),
    metavar="FILE",
    help="The token file (as given to 'graspdb serve --tokens').",
)


@click.group("token")
def token_group() -> None:
    """Bearer tokens for 'graspdb serve --tokens FILE' (the file keeps only their hashes)."""


@token_group.command("add")
@click.argument("name")
@tokens_option
def add_cmd(name, tokens):
    """Make a token for NAME, append its hash to FILE and print the token (once)."""
    from planner.service.tokens import add_token

    token = add_token(tokens, name)
    click.echo(token)
    click.echo(
        f"added {name!r} to {tokens}; the token above is not stored anywhere: give it to "
        "its client now (clients send 'Authorization: Bearer TOKEN')",
        err=True,
    )


@token_group.command("list")
@tokens_option
def list_cmd(tokens):
    """The client names in FILE."""
    from planner.service.tokens import list_tokens

    for name in list_tokens(tokens):
        click.echo(name)


@token_group.command("remove")
@click.argument("name")
@tokens_option
def remove_cmd(name, tokens):
    """Revoke NAME's token (a running server stops accepting it at its next request)."""
    from planner.service.tokens import parse_tokens, remove_token

    remove_token(tokens, name)
    left = parse_tokens(Path(tokens).read_text(encoding="utf-8"), tokens).names
    after = (
        f"{len(left)} tokens left"
        if left
        else "no tokens left: a running server now answers 401 to every request that needs one"
    )
    click.echo(f"removed {name!r} from {tokens}; {after}", err=True)


COMMANDS = [token_group]
