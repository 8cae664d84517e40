"""``graspdb db``: schema management."""

from __future__ import annotations

import click

from cli.options import db_option
from cli.output import echo_json


@click.group("db")
def db_group() -> None:
    """Database schema: show the revision, migrate an older database."""


@db_group.command("upgrade")
@db_option
def upgrade_cmd(db: str | None) -> None:
    """Migrate the database to this graspdb's schema (creating it if missing)."""
    from graspdb.store import Database, upgrade

    database = Database(db, create=True, check=False)
    before, after = upgrade(database.engine)
    if before == after:
        click.echo(f"{database.url}: already at {after}")
    else:
        click.echo(f"{database.url}: migrated {before or 'empty'} -> {after}")


@db_group.command("current")
@db_option
def current_cmd(db: str | None) -> None:
    """Print the database's schema revision and this code's head."""
    from graspdb.store import Database
    from graspdb.store.db import current_revision, known_revisions

    database = Database(db, create=False, check=False)
    rev = current_revision(database.engine)
    _, head = known_revisions()
    click.echo(f"database: {rev or 'empty'}  code head: {head}")


@db_group.command("check")
@db_option
@click.option("--json", "as_json", is_flag=True, help="The report as JSON.")
def check_cmd(db: str | None, as_json: bool) -> None:
    """Check the file: SQLite's integrity and foreign keys, the schema revision, and that
    every packed grasp list and pair is sound. Read-only. Exit 1 if a problem is found."""
    from dataclasses import asdict

    from graspdb.errors import SchemaError
    from graspdb.store.check import check_database
    from graspdb.store.db import _sqlite_path, resolve_url

    url = resolve_url(db)
    path = _sqlite_path(url)
    if path is None:
        raise SchemaError(f"{url}: db check reads SQLite files only")
    report = check_database(path)
    if as_json:
        echo_json(dict(asdict(report), ok=report.ok))
    else:
        click.echo(f"{report.path}: schema {report.revision or '?'} (code head {report.head})")
        if report.empty:
            click.echo("  empty: no tables (created, never written to); nothing more to check")
        for what, n in report.checked.items():
            click.echo(f"  {what}: {n} checked, {report.counts.get(what, 0)} problems")
        for what, found in report.problems.items():
            more = report.counts[what] - len(found)
            for line in found:
                click.echo(f"  {what}: {line}")
            if more:
                click.echo(f"  {what}: ... and {more} more")
        click.echo("ok" if report.ok else f"{sum(report.counts.values())} problems found")
    if not report.ok:
        raise SystemExit(1)


COMMANDS = [db_group]
