"""Overload: 16 concurrent 500-cargo plans at 1.5 s against the default service.

    python -m bench.overload                 # starts `python -m service serve` on a free port
    python -m bench.overload --clients 16 --time-limit-ms 1500

Every 200 must arrive within its deadline (+25%), every other answer must be an
immediate 503 with an integer Retry-After (immediate: before half the time limit, i.e.
it never waited for a plan), /healthz must answer within 1 s throughout, and the
service must plan normally afterwards. The load comes from one asyncio client in this
process (16 threads of synchronous clients on the same 2 cores cost the measurement
half a second). Prints one table and exits 1 if any of that fails.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import threading
import time
from dataclasses import dataclass

import httpx

from service.instances import warehouse_request
from tests.servers import ServerProcess


@dataclass
class Answer:
    status: int
    seconds: float
    code: str | None
    retry_after: str | None
    server_ms: float | None = None  # the plan's own elapsed_ms, from its arrival


def run(base: str, n_clients: int, limit_ms: int, cargo: int) -> dict:
    body = json.dumps(warehouse_request(cargo, 1, levels=4, aisles=20, slots=40,
                                        solver={"time_limit_ms": limit_ms, "seed": 1})).encode()
    headers = {"content-type": "application/json"}
    answers: list[Answer] = []
    health: list[float] = []
    stop = threading.Event()

    async def clients_at_once() -> None:
        limits = httpx.Limits(max_connections=n_clients + 4)
        async with httpx.AsyncClient(timeout=60, limits=limits) as http:
            async def one() -> None:
                t = time.perf_counter()
                r = await http.post(f"{base}/v1/plans", content=body, headers=headers)
                seconds = time.perf_counter() - t
                answer = r.json()
                code = answer.get("error", {}).get("code") if r.status_code != 200 else None
                server = answer["solver"]["elapsed_ms"] if r.status_code == 200 else None
                answers.append(Answer(r.status_code, seconds, code, r.headers.get("retry-after"), server))

            await asyncio.gather(*(one() for _ in range(n_clients)))

    def probe() -> None:
        while not stop.is_set():
            t = time.perf_counter()
            try:
                httpx.get(f"{base}/healthz", timeout=5)
                health.append(time.perf_counter() - t)
            except httpx.TransportError:
                health.append(float("inf"))
            time.sleep(0.1)

    prober = threading.Thread(target=probe)
    prober.start()
    asyncio.run(clients_at_once())
    stop.set()
    prober.join()
    after = httpx.post(f"{base}/v1/plans", content=body, headers=headers, timeout=60)
    ready = httpx.get(f"{base}/readyz", timeout=5).status_code
    return {"answers": answers, "health": health, "after": after.status_code, "ready": ready, "sent": n_clients}


def report(result: dict, limit_ms: int) -> bool:
    answers: list[Answer] = result["answers"]
    ok = sorted(a.seconds for a in answers if a.status == 200)
    refused = [a for a in answers if a.status != 200]
    limit = limit_ms / 1000
    if len(answers) != result["sent"]:
        print(f"only {len(answers)} of {result['sent']} requests were answered")
        return False
    checks = {
        "every 200 within its deadline +25%": all(s <= 1.25 * limit for s in ok),
        "every other answer an immediate 503 with an integer Retry-After": all(
            a.status == 503 and a.seconds < 0.5 * limit and (a.retry_after or "").isdigit() for a in refused),
        "/healthz within 1 s throughout": max(result["health"], default=0) < 1.0,
        "healthy after (a plan 200, /readyz 200)": result["after"] == 200 and result["ready"] == 200,
    }
    pct = lambda xs, q: xs[min(len(xs) - 1, int(q * len(xs)))] if xs else float("nan")  # noqa: E731
    codes: dict[str, int] = {}
    for a in refused:
        codes[a.code or str(a.status)] = codes.get(a.code or str(a.status), 0) + 1
    print(f"\n{len(answers)} concurrent plans, time_limit_ms {limit_ms}\n")
    print("| answered | count | p50 s | p99 s | max s |")
    print("|---|---|---|---|---|")
    print(f"| 200 | {len(ok)} | {pct(ok, 0.5):.3f} | {pct(ok, 0.99):.3f} | {max(ok, default=float('nan')):.3f} |")
    ref = sorted(a.seconds for a in refused)
    print(f"| 503 ({', '.join(f'{k} {v}' for k, v in codes.items()) or 'none'}) | {len(refused)} | "
          f"{pct(ref, 0.5):.3f} | {pct(ref, 0.99):.3f} | {max(ref, default=float('nan')):.3f} |")
    print(f"\nserver-side elapsed_ms of the 200s: {sorted(a.server_ms for a in answers if a.status == 200)}")
    print(f"/healthz: {len(result['health'])} probes, max {max(result['health'], default=0) * 1000:.0f} ms; "
          f"Retry-After values: {sorted({a.retry_after for a in refused if a.retry_after})}")
    for name, passed in checks.items():
        print(f"- [{'x' if passed else ' '}] {name}")
    return all(checks.values())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.overload")
    parser.add_argument("--clients", type=int, default=16)
    parser.add_argument("--time-limit-ms", type=int, default=1500)
    parser.add_argument("--cargo", type=int, default=500)
    parser.add_argument("--url", help="an already running service (default: start one)")
    args = parser.parse_args(argv)
    server = None if args.url else ServerProcess()
    base = args.url or server.base
    try:
        result = run(base, args.clients, args.time_limit_ms, args.cargo)
    finally:
        if server is not None:
            server.close()
    return 0 if report(result, args.time_limit_ms) else 1


if __name__ == "__main__":
    raise SystemExit(main())
