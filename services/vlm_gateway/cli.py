"""`torc vlm cache stats|export FILE|import FILE`: look into and ship the answer cache.

A run's recorded answers travel as JSONL (`export`), are added to another machine's cache
(`import`) and replayed there with ``--vlm-backend replay``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from protocol.errors import TorcError
from services.vlm_gateway.cache import AnswerCache
from services.vlm_gateway.config import DEFAULT_CACHE_DIR, cache_dir

EPILOG = """examples:
  torc vlm cache stats                        entries, models, tokens of out/vlm_cache
  torc vlm cache export run1.jsonl            every recorded answer, one JSON line each
  torc vlm cache import run1.jsonl --vlm-cache out/replay
  torc bench --vlm-backend replay --vlm-cache out/replay ...
"""


def add_vlm_cli_args(parser: argparse.ArgumentParser) -> None:
    """Flags of `torc vlm`."""
    parser.add_argument("what", choices=["cache"], help="what to work on (the answer cache)")
    parser.add_argument("action", choices=["stats", "export", "import"], help="what to do")
    parser.add_argument("file", nargs="?", type=Path, help="JSONL file of export and import")
    parser.add_argument(
        "--vlm-cache", type=Path, default=None, metavar="DIR",
        help=f"cache folder (default: $TORC_VLM_CACHE, else {DEFAULT_CACHE_DIR})",
    )  # fmt: skip


def cmd_vlm(args: argparse.Namespace) -> int:
    """Run `torc vlm cache ...`; 0 on success, 2 on a bad file or folder."""
    if args.action in ("export", "import") and args.file is None:
        print(f"error: `torc vlm cache {args.action}` needs a FILE", file=sys.stderr)
        return 2
    folder = cache_dir(args.vlm_cache)
    if args.action in ("stats", "export") and not folder.is_dir():
        print(
            f"error: no VLM cache in {folder} (set --vlm-cache or TORC_VLM_CACHE)", file=sys.stderr
        )
        return 2
    try:
        cache = AnswerCache(folder)
        try:
            if args.action == "stats":
                print(json.dumps(cache.stats(), indent=2, sort_keys=True))
            elif args.action == "export":
                n = cache.export_jsonl(args.file)
                print(f"[vlm] exported {n} answer(s) from {cache.path} to {args.file}")
            else:
                added, present = cache.import_jsonl(args.file)
                print(f"[vlm] imported {added} answer(s) into {cache.path}; {present} were there")
        finally:
            cache.close()
    except (TorcError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0
