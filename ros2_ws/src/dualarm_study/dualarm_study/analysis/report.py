"""The comparison table of a study as Markdown, from a metrics.json mapping."""

from __future__ import annotations

from .metrics import worst


def _fmt(x: float | None, digits: int = 2) -> str:
    return "—" if x is None else f"{x:.{digits}f}"


def markdown_report(metrics: dict, title: str = "dualarm study") -> str:
    """One row per controller and phase: worst-joint values over both arms."""
    controllers = [k for k in metrics if k != "meta"]
    lines = [f"# {title}", ""]
    meta = metrics.get("meta", {})
    if meta:
        lines += [f"Scenario `{meta.get('scenario', '?')}`, gain set `{meta.get('gain_set', '?')}`,"
                  f" controller rate {meta.get('rate_hz', '?')} Hz.", ""]
    lines += [
        "| controller | phase | RMS e (deg) | max abs e (deg) | RMS e_s (deg) | peak tau (N·m)"
        " | recovery (s) | chattering (N·m) | direction gain at end |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name in controllers:
        for p in metrics[name]["phases"]:
            gains = p.get("nussbaum_gain_end")
            n_end = "—" if gains is None else ", ".join(
                f"{g:.3g}" for arm in gains for g in arm)
            recovery = _fmt(p["recovery_s"])
            if p.get("direction_change") and p["recovery_s"] is None and p.get("reached"):
                recovery = "not within phase"
            lines.append(
                f"| {name} | {p['name']} | {_fmt(worst(p['rms_error_deg']))}"
                f" | {_fmt(worst(p['max_abs_error_deg']))}"
                f" | {_fmt(worst(p['rms_sync_error_deg']))}"
                f" | {_fmt(worst(p['peak_torque_nm']), 1)}"
                f" | {recovery} | {_fmt(p['chattering_nm'], 3)} | {n_end} |"
            )
    lines.append("")
    for name in controllers:
        t = metrics[name].get("diverged_at_s")
        if t is not None:
            why = metrics[name].get("divergence_reason") or "diverged"
            lines.append(f"- **{name} diverged at t = {t:.2f} s** ({why}); metrics stop there.")
        fault = metrics[name].get("plant_fault")
        if fault:
            lines.append(f"- **plant fault in the {name} run at t = {fault['t_s']:.2f} s** "
                         f"({fault['reason']}); metrics stop there.")
        hits = metrics[name].get("joint_limit_hits") or {}
        listed = [f"{joint} {kind} x{n}" for kind, joints in hits.items()
                  for joint, n in joints.items() if n]
        if listed:
            lines.append(f"- {name}: joints reached their URDF limits: {', '.join(listed)}.")
    lines += ["", "Errors are worst joint over all arms; `—` means not applicable or not reached.",
              "Recovery: time from a direction change until every |e| < 1 deg for 1 s. The last",
              "column is the gain the law applies to tau0 (N(zeta) in `paper` mode).", ""]
    return "\n".join(lines)
