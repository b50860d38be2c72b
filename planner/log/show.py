"""``planner replay``'s text output: the summary a person reads (``--json`` is the same data)."""

from __future__ import annotations

from typing import Any


def print_log_summary(data: dict[str, Any]) -> None:
    damaged = "DAMAGED" if data.get("damaged") else "TRUNCATED"
    state = "complete" if data["complete"] else f"{damaged}: {data['problem']}"
    print(f"{data['log']}: {state}")
    print(f"  site        {data['site'] or '-'}   seed {data['seed']}   written by {data['planner'] or '-'}")
    vehicles = data["vehicles"]
    print(f"  vehicles    {len(vehicles)} ({', '.join(map(str, vehicles))})")
    search = data["search_time_s"]
    search_text = "-" if search is None else f"{search:.1f} s of search (vehicles' time)"
    print(f"  duration    {data['duration_s']:.1f} s logged, {search_text}")
    print(
        f"  generations {data['generations']}   distance {data['distance_m']:.1f} m   "
        f"stopped by {data['stopped_by'] or '-'}"
    )
    for k, s in enumerate(data["sources"], 1):
        print(
            f"  source {k}    ({s['x']:.2f}, {s['y']:.2f}) m = {s['lat']:.7f}, {s['lon']:.7f}"
            f"   concentration {s['concentration']:.4g}"
        )
    lost = data["vehicles_lost"] or "none"
    print(f"  link losses {len(data['link_losses'])} event(s); still lost at the end: {lost}")
    for event in data["link_losses"][:10]:
        print(f"              {event}")
    frames = data["frames"]
    print(f"  frames      {frames['in']} received, {frames['out']} sent; {data['messages']} log messages")
    for kind, count in data["message_counts"].items():
        print(f"    {kind:<40} {count}")
    check = data.get("verify")
    if check is not None:
        if check["ok"]:
            note = f" ({check['note']})" if check["note"] else ""
            print(f"  verify      ok: {check['generations']} generations reproduced exactly{note}")
        else:
            print(f"  verify      DIVERGED after {check['generations']} generations: {check['divergence']}")
