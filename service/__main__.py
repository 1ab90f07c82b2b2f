"""Command line: serve, plan a request file, compile the kernels, export the OpenAPI contract,
train."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path


def _serve(args: argparse.Namespace) -> int:
    from service.api.server import serve
    from service.config import get_settings

    serve(get_settings(), args.host, args.port)
    return 0


def _plan(args: argparse.Namespace) -> int:
    from pydantic import ValidationError

    from service.config import get_settings
    from service.domain.errors import ServiceError
    from service.domain.schemas import PlanRequest
    from service.model.threads import single_threaded_kernels
    from service.planning.planner import Planner
    from service.store import ModelStore

    settings = get_settings()
    single_threaded_kernels()  # as the service plans
    try:
        request = PlanRequest.model_validate_json(Path(args.request).read_bytes())
        store = ModelStore(settings.model_store, settings.model_name, settings.model_version)
        if request.solver.heuristic != "expert":
            store.reload()
        response = Planner(settings, store).plan(request)
    except ValidationError as exc:
        print(exc, file=sys.stderr)
        return 2
    except ServiceError as exc:
        print(json.dumps(exc.body()), file=sys.stderr)
        return 2
    if args.svg:
        from service.planning.view import render

        Path(args.svg).write_text(render(request, response))
    print(response.model_dump_json(by_alias=True, indent=2))
    return 0


def _compile(args: argparse.Namespace) -> int:
    """Plan the warm-up requests once, so that numba writes every kernel to its on-disk
    cache: a container image that runs this when it is built answers /readyz in seconds
    instead of compiling for minutes at each start (on a CPU of the same kind)."""
    import time

    from service.config import get_settings
    from service.planning.planner import Planner
    from service.runtime import warmup
    from service.store import ModelStore

    settings = get_settings()
    store = ModelStore(settings.model_store, settings.model_name, settings.model_version)
    store.reload()
    t = time.perf_counter()
    warmup.compile_kernels(Planner(settings, store), neural=store.default() is not None)
    logging.getLogger("service").info("kernels compiled in %.1f s", time.perf_counter() - t)
    return 0


def _openapi(args: argparse.Namespace) -> int:
    from service.api.openapi import render

    text = render()
    if args.output:
        Path(args.output).write_text(text)
    else:
        sys.stdout.write(text)
    return 0


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    parser = argparse.ArgumentParser(prog="python -m service")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("serve", help="start the HTTP service")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8000)
    p.set_defaults(func=_serve)
    p = sub.add_parser("plan", help="plan a request file and print the response JSON")
    p.add_argument("request", help="path of a PlanRequest JSON file")
    p.add_argument("--svg", metavar="FILE", help="also write the plan's picture (SVG) to FILE")
    p.set_defaults(func=_plan)
    p = sub.add_parser("compile", help="compile every kernel into numba's on-disk cache and exit")
    p.set_defaults(func=_compile)
    p = sub.add_parser("openapi", help="print (or write) the OpenAPI contract")
    p.add_argument("-o", "--output")
    p.set_defaults(func=_openapi)
    sub.add_parser("train", help="train a NAHACO model (options: python -m service train --help)")
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["train"]:  # the trainer parses its own options
        from service.model.train import main as train_main

        return train_main(argv[1:])
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    raise SystemExit(main())
