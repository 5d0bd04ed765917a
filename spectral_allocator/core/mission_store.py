"""The coordinator's mission state on disk: SQLite in WAL mode, one transaction per change.

A coordinator killed outright (``kill -9``, power cut of its process) and started again
with the same ``state_dir`` resumes where it was: the same map id, the allocation of
the newest epoch (so that epochs keep increasing; agents ignore an epoch that is not
newer than theirs), the explored and unreachable nodes and the victim record. Every change that
matters is committed before it is acted on: a victim is recorded before its report is
acknowledged, an allocation before it is published. What is lost between a change
and its commit is only what agents send again anyway (cumulative progress,
unacknowledged victim reports).

Schema (``SCHEMA_VERSION`` 1)::

    schema_version(version INTEGER)                       -- one row
    mission(id INTEGER PRIMARY KEY CHECK (id = 1),        -- one row per store
            map_id TEXT, epoch INTEGER, allocation TEXT,  -- the allocation document (JSON)
            labels TEXT,                                  -- node index -> robot index (JSON list)
            reallocations INTEGER, reports_received INTEGER, time_s REAL)
    explored(node INTEGER PRIMARY KEY)                    -- graph node indices
    unreachable(node INTEGER PRIMARY KEY)                 -- given up by the team (every
                                                          -- working group of robots)
    given_up(node INTEGER, robot TEXT,                    -- given up by one robot (a store
             PRIMARY KEY (node, robot))                   -- made before gets it empty)
    victims(ord INTEGER PRIMARY KEY,                      -- order of recording
            victim_id TEXT UNIQUE,                        -- JSON (integer or string id)
            robot TEXT, time_s REAL, x REAL, y REAL, reports INTEGER)
    sightings(ord INTEGER PRIMARY KEY, victim_id TEXT,    -- every report's own position (the
              report_id TEXT UNIQUE, robot TEXT,          -- record's is their consensus); a
              x REAL, y REAL, time_s REAL)                -- store made before gets it empty
    meta(key TEXT PRIMARY KEY, value TEXT)                -- e.g. coordinator_id

Durability: ``journal_mode=WAL`` with ``synchronous=NORMAL`` survives the crash of
the process at any point (a transaction is either in the WAL or not); a power loss
of the machine may lose the last transactions, not corrupt the file. Node indices
are those of the graph of ``map_id`` (a content hash: same map, same graph, same
indices).

A file that is not a store of this schema version is refused with
:class:`StoreError` (a ``ValueError``) naming the file and the problem.

Examples
--------
>>> store = MissionStore(None)          # in memory
>>> store.begin_mission("abc", {"epoch": 1, "robots": []}, [0, 0])
>>> store.add_explored([1], time_s=2.0)
>>> store.load()["explored"]
[1]
"""

from __future__ import annotations

import json
import os
import sqlite3
from collections.abc import Iterable
from pathlib import Path

SCHEMA_VERSION = 1
#: File name inside the coordinator's ``state_dir``.
STORE_FILE = "mission.sqlite3"

_SCHEMA = """
CREATE TABLE IF NOT EXISTS schema_version (version INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS mission (
    id INTEGER PRIMARY KEY CHECK (id = 1),
    map_id TEXT NOT NULL,
    epoch INTEGER NOT NULL,
    allocation TEXT NOT NULL,
    labels TEXT NOT NULL,
    reallocations INTEGER NOT NULL DEFAULT 0,
    reports_received INTEGER NOT NULL DEFAULT 0,
    time_s REAL NOT NULL DEFAULT 0
);
CREATE TABLE IF NOT EXISTS explored (node INTEGER PRIMARY KEY);
CREATE TABLE IF NOT EXISTS unreachable (node INTEGER PRIMARY KEY);
CREATE TABLE IF NOT EXISTS given_up (node INTEGER NOT NULL, robot TEXT NOT NULL,
                                     PRIMARY KEY (node, robot));
CREATE TABLE IF NOT EXISTS victims (
    ord INTEGER PRIMARY KEY,
    victim_id TEXT NOT NULL UNIQUE,
    robot TEXT NOT NULL,
    time_s REAL NOT NULL,
    x REAL NOT NULL,
    y REAL NOT NULL,
    reports INTEGER NOT NULL
);
CREATE TABLE IF NOT EXISTS sightings (
    ord INTEGER PRIMARY KEY,
    victim_id TEXT NOT NULL,
    report_id TEXT NOT NULL UNIQUE,
    robot TEXT NOT NULL,
    x REAL NOT NULL,
    y REAL NOT NULL,
    time_s REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
"""


class StoreError(ValueError):
    """A state file that cannot be used (not SQLite, corrupt, another schema version)."""


class StateDirError(ValueError):
    """A ``state_dir`` that cannot hold a store (a file, not writable): nothing to move aside."""


def check_state_dir(state_dir: str | os.PathLike) -> Path:
    """``state_dir`` as a directory this process can write (created if missing).

    Raises :class:`StateDirError` naming the directory and the reason.
    """
    directory = Path(state_dir)
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise StateDirError(f"state_dir: {directory} exists and is not a directory") from None
    except OSError as error:
        raise StateDirError(f"state_dir: {directory}: cannot be created: {error.strerror or error}") from None
    if not directory.is_dir():
        raise StateDirError(f"state_dir: {directory} is not a directory")
    probe = directory / f".write-test-{os.getpid()}"
    try:
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as error:
        raise StateDirError(f"state_dir: {directory} is not writable: {error.strerror or error}") from None
    return directory


class MissionStore:
    """Persistent mission state; ``path`` None or ``""`` keeps it in memory (no persistence).

    Every public method that changes state is one transaction, committed when it
    returns. Not thread-safe: the coordinator calls it from its executor thread only.
    """

    def __init__(self, path: str | os.PathLike | None):
        self.path = str(path) if path else ":memory:"
        try:
            # isolation_level=None: no implicit transactions; each change below is an
            # explicit BEGIN IMMEDIATE ... COMMIT.
            self._db = sqlite3.connect(self.path, isolation_level=None, check_same_thread=False)
            mode = self._db.execute("PRAGMA journal_mode=WAL").fetchone()[0]
            if self.path != ":memory:" and mode.lower() != "wal":
                raise StoreError(f"{self.path}: journal_mode is {mode!r}, WAL could not be set")
            self._db.execute("PRAGMA synchronous=NORMAL")
            self._db.execute("PRAGMA foreign_keys=ON")
            with self._transaction():
                for statement in _SCHEMA.split(";"):
                    if statement.strip():
                        self._db.execute(statement)
                rows = self._db.execute("SELECT version FROM schema_version").fetchall()
                if not rows:
                    self._db.execute("INSERT INTO schema_version VALUES (?)", (SCHEMA_VERSION,))
                elif [r[0] for r in rows] != [SCHEMA_VERSION]:
                    raise StoreError(f"{self.path}: schema version {[r[0] for r in rows]} is not "
                                     f"{SCHEMA_VERSION}")
            check = self._db.execute("PRAGMA quick_check").fetchone()[0]
            if check != "ok":
                raise StoreError(f"{self.path}: integrity check failed: {check}")
        except sqlite3.DatabaseError as error:
            self.close()
            raise StoreError(f"{self.path}: not a usable mission store: {error}") from None
        except StoreError:
            self.close()
            raise

    @classmethod
    def in_dir(cls, state_dir: str | os.PathLike) -> MissionStore:
        """The store ``state_dir/mission.sqlite3`` (the directory is created).

        Raises :class:`StateDirError` when ``state_dir`` cannot hold a store.
        """
        return cls(check_state_dir(state_dir) / STORE_FILE)

    # ------------------------------------------------------------------ writes

    def _transaction(self):
        return _Transaction(self._db)

    def begin_mission(self, map_id: str, allocation: dict, labels: Iterable[int], *,
                      explored: Iterable[int] = (), victims: Iterable[dict] = (),
                      reallocations: int = 0, reports_received: int = 0, time_s: float = 0.0,
                      unreachable: Iterable[int] = (), given_up: dict | None = None,
                      sightings: Iterable[dict] = ()) -> None:
        """Replace the stored mission by this one: a new map or team (with what the tracker
        carried over: ``explored``, ``unreachable`` (the team's), ``given_up`` ({robot:
        node indices}), ``victims``, ``sightings``) or an explicit new mission."""
        with self._transaction():
            for table in ("mission", "explored", "unreachable", "given_up", "victims", "sightings"):
                self._db.execute(f"DELETE FROM {table}")
            self._db.execute(
                "INSERT INTO mission (id, map_id, epoch, allocation, labels, reallocations, "
                "reports_received, time_s) VALUES (1, ?, ?, ?, ?, ?, ?, ?)",
                (map_id, int(allocation["epoch"]), json.dumps(allocation),
                 json.dumps([int(v) for v in labels]), int(reallocations), int(reports_received),
                 float(time_s)))
            self._db.executemany("INSERT OR IGNORE INTO explored VALUES (?)",
                                 [(int(i),) for i in explored])
            self._db.executemany("INSERT OR IGNORE INTO unreachable VALUES (?)",
                                 [(int(i),) for i in unreachable])
            for robot, nodes in (given_up or {}).items():
                self._insert_given_up(robot, nodes)
            for victim in victims:
                self._insert_victim(victim)
            for seen in sightings:
                self._insert_sighting(seen["victim_id"], seen)

    def set_allocation(self, allocation: dict, labels: Iterable[int], reallocations: int) -> None:
        """A newer allocation (epoch) of the stored mission."""
        with self._transaction():
            self._update("epoch = ?, allocation = ?, labels = ?, reallocations = ?",
                         int(allocation["epoch"]), json.dumps(allocation),
                         json.dumps([int(v) for v in labels]), int(reallocations))

    def add_explored(self, nodes: Iterable[int], time_s: float) -> None:
        """Node indices newly explored, and the latest simulated time seen (s)."""
        with self._transaction():
            self._db.executemany("INSERT OR IGNORE INTO explored VALUES (?)", [(int(i),) for i in nodes])
            self._update("time_s = max(time_s, ?)", float(time_s))

    def add_given_up(self, robot: str, nodes: Iterable[int]) -> None:
        """Node indices ``robot`` gave up (goals not reached in time)."""
        with self._transaction():
            self._insert_given_up(robot, nodes)

    def _insert_given_up(self, robot: str, nodes: Iterable[int]) -> None:
        self._db.executemany("INSERT OR IGNORE INTO given_up VALUES (?, ?)",
                             [(int(i), str(robot)) for i in nodes])

    def add_unreachable(self, nodes: Iterable[int]) -> None:
        """Node indices the team gave up (:mod:`~spectral_allocator.core.give_ups`)."""
        with self._transaction():
            self._db.executemany("INSERT OR IGNORE INTO unreachable VALUES (?)",
                                 [(int(i),) for i in nodes])

    def add_victim(self, victim: dict, reports_received: int, *, sighting: dict | None = None) -> None:
        """A new victim record (``victim_id``, ``robot``, ``time_s``, ``x``, ``y``, ``reports``)
        and the sighting (``robot``, ``report_id``, ``x``, ``y``, ``time_s``) it came from."""
        with self._transaction():
            self._insert_victim(victim)
            if sighting is not None:
                self._insert_sighting(victim["victim_id"], sighting)
            self._update("reports_received = ?", int(reports_received))

    def count_report(self, victim_id, reports: int, reports_received: int, *,
                     sighting: dict | None = None, position: tuple | None = None) -> None:
        """Another report of a recorded victim: its sighting (a new report id), and the
        record's ``position`` (x, y, robot, time_s) from the consensus, when given."""
        with self._transaction():
            self._db.execute("UPDATE victims SET reports = ? WHERE victim_id = ?",
                             (int(reports), json.dumps(victim_id)))
            if sighting is not None:
                self._insert_sighting(victim_id, sighting)
            if position is not None:
                x, y, robot, time_s = position
                self._db.execute("UPDATE victims SET x = ?, y = ?, robot = ?, time_s = ? "
                                 "WHERE victim_id = ?", (float(x), float(y), robot, float(time_s),
                                                         json.dumps(victim_id)))
            self._update("reports_received = ?", int(reports_received))

    def _insert_sighting(self, victim_id, seen: dict) -> None:
        self._db.execute(
            "INSERT OR IGNORE INTO sightings (victim_id, report_id, robot, x, y, time_s) "
            "VALUES (?, ?, ?, ?, ?, ?)", (json.dumps(victim_id), seen["report_id"], seen["robot"],
                                         float(seen["x"]), float(seen["y"]), float(seen["time_s"])))

    def get_meta(self, key: str) -> str | None:
        """A stored setting of the store itself (e.g. ``coordinator_id``), or None."""
        row = self._db.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return None if row is None else row[0]

    def set_meta(self, key: str, value: str) -> None:
        with self._transaction():
            self._db.execute("INSERT OR REPLACE INTO meta VALUES (?, ?)", (key, str(value)))

    def _insert_victim(self, victim: dict) -> None:
        self._db.execute(
            "INSERT INTO victims (victim_id, robot, time_s, x, y, reports) VALUES (?, ?, ?, ?, ?, ?)",
            (json.dumps(victim["victim_id"]), victim["robot"], float(victim["time_s"]),
             float(victim["x"]), float(victim["y"]), int(victim["reports"])))

    def _update(self, assignments: str, *values) -> None:
        cursor = self._db.execute(f"UPDATE mission SET {assignments} WHERE id = 1", values)
        if cursor.rowcount != 1:
            raise StoreError(f"{self.path}: no mission stored (begin_mission first)")

    # ------------------------------------------------------------------ reads

    def load(self) -> dict | None:
        """The stored mission, or None: ``map_id``, ``epoch``, ``allocation``, ``labels``,
        ``explored`` and ``unreachable`` (the team's; sorted indices), ``given_up``
        ({robot: sorted indices}), ``victims`` (in recording order),
        ``reallocations``,
        ``reports_received``, ``time_s``.

        Raises :class:`StoreError` when a stored document does not parse.
        """
        try:
            row = self._db.execute(
                "SELECT map_id, epoch, allocation, labels, reallocations, reports_received, time_s "
                "FROM mission WHERE id = 1").fetchone()
            if row is None:
                return None
            explored = [r[0] for r in self._db.execute("SELECT node FROM explored ORDER BY node")]
            unreachable = [r[0] for r in self._db.execute("SELECT node FROM unreachable ORDER BY node")]
            given_up: dict = {}
            for node, robot in self._db.execute("SELECT node, robot FROM given_up ORDER BY robot, node"):
                given_up.setdefault(robot, []).append(node)
            victims = [{"victim_id": json.loads(v[0]), "robot": v[1], "time_s": v[2], "x": v[3],
                        "y": v[4], "reports": v[5]}
                       for v in self._db.execute(
                           "SELECT victim_id, robot, time_s, x, y, reports FROM victims ORDER BY ord")]
            sightings = [{"victim_id": json.loads(v[0]), "report_id": v[1], "robot": v[2], "x": v[3],
                          "y": v[4], "time_s": v[5]}
                         for v in self._db.execute("SELECT victim_id, report_id, robot, x, y, time_s "
                                                   "FROM sightings ORDER BY ord")]
            allocation, labels = json.loads(row[2]), json.loads(row[3])
        except (sqlite3.DatabaseError, json.JSONDecodeError, TypeError) as error:
            raise StoreError(f"{self.path}: stored mission unreadable: {error}") from None
        if not isinstance(allocation, dict) or allocation.get("epoch") != row[1]:
            raise StoreError(f"{self.path}: stored allocation does not match epoch {row[1]}")
        return {"map_id": row[0], "epoch": row[1], "allocation": allocation, "labels": labels,
                "reallocations": row[4], "reports_received": row[5], "time_s": row[6],
                "explored": explored, "unreachable": unreachable, "given_up": given_up, "victims": victims,
                "sightings": sightings}

    @property
    def epoch(self) -> int:
        """The stored epoch (0 when nothing is stored)."""
        row = self._db.execute("SELECT epoch FROM mission WHERE id = 1").fetchone()
        return 0 if row is None else int(row[0])

    def close(self) -> None:
        db = getattr(self, "_db", None)
        if db is not None:
            db.close()
            self._db = None


class _Transaction:
    """``BEGIN IMMEDIATE`` ... ``COMMIT``, or ``ROLLBACK`` when the block raises.

    A failure of SQLite (disk full, I/O error, a locked file) becomes a
    :class:`StoreError`, so that the caller refuses the change it was persisting
    (e.g. does not acknowledge a victim report: the agent sends it again).
    """

    def __init__(self, db: sqlite3.Connection | None):
        if db is None:
            raise StoreError("mission store is closed")
        self._db = db

    def __enter__(self):
        try:
            self._db.execute("BEGIN IMMEDIATE")
        except sqlite3.Error as error:
            raise StoreError(f"mission store: cannot begin a transaction: {error}") from None
        return self._db

    def __exit__(self, exc_type, exc, tb):
        try:
            self._db.execute("ROLLBACK" if exc_type else "COMMIT")
        except sqlite3.Error as error:
            try:
                self._db.execute("ROLLBACK")
            except sqlite3.Error:
                pass   # no transaction left open
            raise StoreError(f"mission store: commit failed: {error}") from None
        if exc_type is not None and issubclass(exc_type, sqlite3.Error):
            raise StoreError(f"mission store: write failed: {exc}") from None
        return False


__all__ = ["SCHEMA_VERSION", "STORE_FILE", "MissionStore", "StateDirError", "StoreError",
           "check_state_dir"]
