"""A gradient check's report as Markdown."""



def _fmt(v, spec=".2e"):
    return "—" if v is None else format(v, spec)


def markdown_table(report: dict, title: str | None = None) -> str:
    """The report of one `check_gradients` call as Markdown."""
    ref = report["reference"]
    rich = ref["richardson"]
    lines = []
    if title:
        lines += [f"### {title}", ""]
    lines += [
        f"{report['n_params']} parameters; reference: {ref['method']} (loss {ref['loss']:.6e}, "
        f"‖∇‖ = {ref['norm']:.3e}). Richardson central differences (h0 = {rich['h0']:g}, "
        f"{rich['levels']} levels) agree to {_fmt(rich['rel_l2'])} relative "
        f"(cosine {_fmt(rich['cosine'], '.12f')}; own error estimate {_fmt(rich['error_estimate_rel'])}).",
        "",
        "| method | dtype | FD step | rel. L2 error | cosine | worst component | time / gradient, median "
        "(min) (s) | compile (s) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in report["methods"]:
        lines.append(f"| {r['name']} | {r['dtype']} | {_fmt(r['step'], '.0e')} | {_fmt(r['rel_l2'])} "
                     f"| {_fmt(r['cosine'], '.10f')} | {_fmt(r['worst'])} | {_fmt(r['time_s'], '.3e')} "
                     f"({_fmt(r.get('time_min_s'), '.3e')}) "
                     f"| {_fmt(r['compile_s'], '.2f')} |")
    t = report["timing"]
    if "loss_float64_s" in t:
        lines += ["", f"One loss evaluation (float64): {t['loss_float64_s']:.3e} s median, "
                  f"{t['loss_float64_min_s']:.3e} s min."]
    if "fd_central_sequential_float64_s" in t:
        lines.append(f"Central differences as {2 * report['n_params']} sequential loss calls (float64): "
                     f"{t['fd_central_sequential_float64_s']:.3e} s median, "
                     f"{t['fd_central_sequential_float64_min_s']:.3e} s min.")
    if t.get("ratios"):
        lines += ["", "| time ratio | median of same-round ratios (AD) / of medians (FD) | from minima |",
                  "|---|---|---|"]
        lines += [f"| {k} | {v:.3g} | {_fmt(t.get('ratios_min', {}).get(k), '.3g')} |"
                  for k, v in t["ratios"].items()]
    if report["fd_sweep"]:
        lines += ["", "Finite differences, relative L2 error against the reference, by step:", ""]
        steps = next(iter(next(iter(report["fd_sweep"].values())).values()))["steps"]
        lines.append("| dtype | scheme | " + " | ".join(f"{h:.0e}" for h in steps) + " |")
        lines.append("|---|---|" + "---|" * len(steps))
        for dname, by in report["fd_sweep"].items():
            for scheme, s in by.items():
                cells = [("**" + _fmt(v, ".1e") + "**") if (v is not None and v == s["best_rel_l2"])
                         else _fmt(v, ".1e") for v in s["rel_l2"]]
                lines.append(f"| {dname} | {scheme} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def adjoint_timing_table(timing: dict) -> str:
    """A `time_gradients` result as Markdown."""
    lines = [f"Reverse-pass cost of each way through the solver ({timing['dtype']}, {timing['repeats']} "
             f"round-robin rounds; ratios against `{timing['baseline']}`):", "",
             "| function | wall median (ms) | wall min (ms) | / loss, same-round median | / loss, minima | "
             "CPU median (ms) | / loss, CPU time | compile (s) |", "|---|---|---|---|---|---|---|---|"]
    for name, r in timing["functions"].items():
        lines.append(f"| {name} | {1e3 * r['median_s']:.2f} | {1e3 * r['min_s']:.2f} | {r['ratio']:.2f} "
                     f"| {r['ratio_min']:.2f} | {1e3 * r['cpu_median_s']:.2f} "
                     f"| {_fmt(r.get('ratio_cpu'), '.2f')} | {_fmt(r['compile_s'], '.1f')} |")
    return "\n".join(lines) + "\n"
