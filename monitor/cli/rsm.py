"""`bearing-monitor rsm`: designs of experiments, response-surface fit with ANOVA, prediction, plots.

    rsm fit TABLE.csv --response COL --terms "A,B,D,A*D,B*D" [--json] [--backward ALPHA] [--plot DIR] [-o M.json]
    rsm predict M.json A=1 B=0 D=5000 [--json]
    rsm alias --design kankar2011 [--terms 2fi]          which terms a design can estimate
    rsm design ccd --factor A=0:1 --factor D=1000:5000:rpm [-o runs.csv]
    rsm plot M.json --out DIR [--hold D=3000]
    rsm run-doe --design type-size-speed [-o table.csv] [--artifact rig_rsm.json]   the DOE on the virtual rig

TABLE may be ``table4``: the paper's Table 4 shipped with the package (PAPER.md §4).
"""
from __future__ import annotations

import argparse
import sys

from monitor.cli._output import print_json, table


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("rsm", help="designs of experiments, response-surface fit + ANOVA, predict, plots",
                       description="Response-surface methodology as in Kankar et al. 2011 (PAPER.md §4–5).")
    rs = p.add_subparsers(dest="rsm_command", metavar="ACTION", required=True)

    f = rs.add_parser("fit", help="least-squares fit and type III ANOVA of a response surface")
    f.add_argument("table", help="CSV with a header row (natural units), or 'table4' for the paper's Table 4")
    f.add_argument("--response", required=True, help="response column, e.g. horizontal")
    f.add_argument("--terms", required=True,
                   help="comma-separated terms: factor columns, '*' products, '^2' squares, e.g. \"A,B,D,A*D,B*D\"; "
                        "or linear / 2fi / quadratic over --factors")
    f.add_argument("--factor", action="append", default=[], metavar="NAME=LOW:HIGH[:UNITS[:LABEL]]",
                   help="coding of a factor (low → −1, high → +1); default: the data's min … max")
    f.add_argument("--factors", default=None, metavar="A,B,C",
                   help="all design factors (columns), also those no term uses: for linear/2fi/quadratic, "
                        "the aliasing check and replicates")
    units = f.add_mutually_exclusive_group()
    units.add_argument("--coded-anova", dest="anova_units", action="store_const", const="coded",
                       help="type III SS in coded units (the default; the paper's Tables 6–7)")
    units.add_argument("--natural-anova", dest="anova_units", action="store_const", const="natural",
                       help="type III SS in natural units, for comparison with packages that do not code")
    f.set_defaults(anova_units="coded")
    f.add_argument("--transform", choices=["none", "log10"], default="none",
                   help="log10: model log10(response), for positive responses spanning decades")
    f.add_argument("--backward", type=float, default=None, metavar="ALPHA",
                   help="backward elimination: drop the least significant term while its p > ALPHA")
    f.add_argument("--no-hierarchy", action="store_true",
                   help="with --backward, allow dropping a term that a remaining interaction contains")
    f.add_argument("--plot", default=None, metavar="DIR", help="write PNGs: predicted vs actual, surfaces per factor pair")
    f.add_argument("--hold", action="append", default=[], metavar="NAME=VALUE",
                   help="with --plot, hold a factor at this natural value (default: its centre)")
    f.add_argument("-o", "--output", default=None, metavar="MODEL.json", help="save the fitted model with its model card")
    f.add_argument("--json", action="store_true", help="print one JSON object")
    f.set_defaults(func=run_fit)

    pr = rs.add_parser("predict", help="predict a response from a saved model")
    pr.add_argument("model", help="MODEL.json written by 'rsm fit -o'")
    pr.add_argument("values", nargs="+", metavar="NAME=VALUE",
                    help="natural value of every model factor; several runs as NAME=v1,v2,...")
    pr.add_argument("--level", type=float, default=0.95, help="confidence level of the intervals (default 0.95)")
    pr.add_argument("--json", action="store_true")
    pr.set_defaults(func=run_predict)

    a = rs.add_parser("alias", help="which terms a design (or a table's runs) can estimate, and their aliases")
    _design_args(a, required=False)
    a.add_argument("--table", default=None, help="analyse the runs of this CSV (or 'table4') instead of a design")
    a.add_argument("--factors", default=None, metavar="A,B,C", help="with --table: the factor columns")
    a.add_argument("--terms", default="2fi", help="model whose estimability to check (default 2fi)")
    a.add_argument("--json", action="store_true")
    a.set_defaults(func=run_alias)

    d = rs.add_parser("design", help="generate a design's runs (natural units) as a table or CSV")
    _design_args(d, required=True)
    d.add_argument("--coded", action="store_true", help="print coded (−1/+1) levels instead of natural units")
    d.add_argument("-o", "--output", default=None, metavar="RUNS.csv")
    d.add_argument("--json", action="store_true")
    d.set_defaults(func=run_design)

    r = rs.add_parser("run-doe", help="run a design's trials on the virtual rig, tabulate responses, fit, ANOVA")
    r.add_argument("--design", required=True, choices=["type-size-speed", "kankar2011", "full", "fractional", "ccd", "bbd"],
                   help="type-size-speed: healthy + each defect type at --widths × --speeds (one defect at a "
                        "time), fitted per type; others: a design over A, B, C (spalls) and D (rpm)")
    r.add_argument("--widths", default="0.5,1,1.5,2", help="type-size-speed: spall widths, mm")
    r.add_argument("--speeds", default="1000,2000,3000,4000,5000", help="type-size-speed: speeds, rpm")
    r.add_argument("--factor", action="append", default=[], metavar="NAME=LOW:HIGH[:UNITS]",
                   help="for full/fractional/ccd/bbd: A, B, C with units mm (width) or present, D in rpm")
    r.add_argument("--generators", default=None)
    r.add_argument("--levels", type=int, default=2)
    r.add_argument("--alpha", default="face")
    r.add_argument("--centre", type=int, default=None)
    r.add_argument("--terms", default=None, help="model to fit for designs other than type-size-speed")
    r.add_argument("--responses", default=None,
                   help="comma-separated, of horizontal, vertical, env_bpfo, env_bpfi, env_2bsf (default all)")
    r.add_argument("--transform", choices=["none", "log10"], default="log10")
    r.add_argument("--replicates", type=int, default=1, help="runs per design point (differ by sensor noise)")
    r.add_argument("--duration", type=float, default=1.0, help="simulated record per run, s")
    r.add_argument("--fs", type=float, default=25600.0, help="sample rate, Hz")
    r.add_argument("--no-sensor", action="store_true", help="rotor acceleration instead of the sensor path")
    r.add_argument("--workers", type=int, default=None, help="processes (default: 2, both cores)")
    r.add_argument("--cache", default=None, help="per-run cache directory ('' disables; default ~/.cache/...)")
    r.add_argument("-o", "--output", default=None, metavar="TABLE.csv", help="write the DOE table")
    r.add_argument("--artifact", default=None, metavar="BUNDLE.json",
                   help="type-size-speed: write the fitted per-type surfaces with their model card")
    r.add_argument("--json", action="store_true")
    r.set_defaults(func=run_doe)

    pl = rs.add_parser("plot", help="PNG plots of a saved model")
    pl.add_argument("model", help="MODEL.json")
    pl.add_argument("--out", required=True, metavar="DIR")
    pl.add_argument("--hold", action="append", default=[], metavar="NAME=VALUE")
    pl.add_argument("--json", action="store_true")
    pl.set_defaults(func=run_plot)


def _design_args(p: argparse.ArgumentParser, required: bool) -> None:
    kinds = ["kankar2011", "full", "fractional", "ccd", "bbd"]
    p.add_argument("--design", required=required, choices=kinds,
                   help="kankar2011 (the paper's 8 runs), full 2^k, fractional 2^(k-p), ccd, bbd")
    p.add_argument("--factor", action="append", default=[], metavar="NAME=LOW:HIGH[:UNITS[:LABEL]]")
    p.add_argument("--generators", default=None, metavar="D=ABC,...", help="fractional (or ccd cube) generators")
    p.add_argument("--levels", type=int, default=2, help="full factorial: levels per factor (default 2)")
    p.add_argument("--alpha", default="rotatable", help="ccd: rotatable, orthogonal, face or a number")
    p.add_argument("--centre", type=int, default=None, help="centre runs (defaults: full/fractional 0, ccd 4, bbd 3)")


def _make_design(args):
    from models.doe import Factor, make_design

    factors = [Factor.parse(s) for s in args.factor]
    opts = {"levels": args.levels}
    if args.generators:
        opts["generators"] = [g.strip() for g in args.generators.split(",") if g.strip()]
    if args.centre is not None:
        opts["centre_points"] = args.centre
    if args.design == "ccd":
        try:
            opts["alpha"] = float(args.alpha)
        except ValueError:
            opts["alpha"] = args.alpha
    return make_design(args.design, factors or None, **opts)


def _pairs(items: list[str], what: str, allow_lists: bool = False) -> dict:
    from simulator.errors import InputError

    out = {}
    for s in items:
        k, eq, v = s.partition("=")
        if not eq or not k.strip():
            raise InputError(f"bad {what} {s!r}: write NAME=VALUE")
        try:
            vals = [float(x) for x in v.split(",")] if allow_lists else [float(v)]
        except ValueError:
            raise InputError(f"bad {what} {s!r}: {v!r} is not a number") from None
        out[k.strip()] = vals if allow_lists else vals[0]
    return out


def run_fit(args: argparse.Namespace) -> int:
    from models.doe import Factor
    from models.rsm import fit_table
    from simulator.errors import InputError

    factors = [Factor.parse(s) for s in args.factor]
    if args.factors:
        from models.doe import kankar2011_factors
        from models.rsm import PACKAGED_TABLES, resolve_table

        _, path = resolve_table(args.table)
        defaults = {f.name: f for f in kankar2011_factors()} if path.resolve() == PACKAGED_TABLES["table4"].resolve() else {}
        given = {f.name for f in factors}
        names = [n.strip() for n in args.factors.split(",") if n.strip()]
        data, _ = resolve_table(args.table)
        for n in names:
            if n in given:
                continue
            if n in defaults:
                factors.append(defaults[n])
                continue
            if n not in data:
                raise InputError(f"--factors: no column {n!r} in {args.table}")
            try:
                lo, hi = float(min(data[n])), float(max(data[n]))
            except (TypeError, ValueError):
                raise InputError(f"--factors: column {n!r} is not numeric") from None
            factors.append(Factor(n, lo, hi))
        order = {n: i for i, n in enumerate(names)}
        factors.sort(key=lambda f: order.get(f.name, len(order)))
    surface = fit_table(args.table, args.response, args.terms, factors or None,
                        backward_alpha=args.backward, hierarchical=not args.no_hierarchy,
                        anova_units=args.anova_units, transform=args.transform)
    paths = []
    if args.plot:
        from monitor.report.plots import surface_plots

        paths = surface_plots(surface, args.plot, _pairs(args.hold, "--hold"))
    if args.output:
        try:
            surface.save(args.output)
        except OSError as exc:
            raise InputError(f"cannot write {args.output}: {exc.strerror or exc}") from None
    if args.json:
        d = surface.to_dict()
        if paths:
            d["plots"] = [str(p) for p in paths]
        print_json(d)
        return 0
    print(surface.report())
    for p in paths:
        print(f"wrote {p}")
    if args.output:
        print(f"wrote {args.output}")
    return 0


def run_predict(args: argparse.Namespace) -> int:
    from models.rsm import load_surface

    surface = load_surface(args.model)
    pts = _pairs(args.values, "value", allow_lists=True)
    res = surface.predict_interval(pts, args.level)
    warnings = surface.outside_range(pts)
    n = len(res["prediction"])
    cols = {k: (v * n if len(v) == 1 else v) for k, v in pts.items()}
    rows = []
    for i in range(n):
        row = {k: cols[k][i] for k in surface.model_factors}
        row["prediction"] = float(res["prediction"][i])
        if res["se_mean"] is not None:
            row.update(se_mean=float(res["se_mean"][i]), ci_low=float(res["ci"][0][i]), ci_high=float(res["ci"][1][i]),
                       pi_low=float(res["pi"][0][i]), pi_high=float(res["pi"][1][i]))
        rows.append(row)
    if res["se_mean"] is None:
        warnings.append("the model has no residual degrees of freedom: no intervals")
    if args.json:
        print_json({"response": surface.response, "level": args.level, "predictions": rows,
                    "prediction": rows[0]["prediction"] if n == 1 else None, "warnings": warnings})
        return 0
    header = surface.model_factors + [surface.response]
    if res["se_mean"] is not None:
        pct = f"{100 * args.level:g}%"
        header += ["se(mean)", f"{pct} CI", f"{pct} PI"]
    out = []
    for r in rows:
        line = [f"{r[k]:g}" for k in surface.model_factors] + [f"{r['prediction']:.6g}"]
        if "se_mean" in r:
            line += [f"{r['se_mean']:.3g}", f"{r['ci_low']:.4g} … {r['ci_high']:.4g}", f"{r['pi_low']:.4g} … {r['pi_high']:.4g}"]
        out.append(line)
    print(table(out, header))
    for w in warnings:
        print(f"! {w}", file=sys.stderr)
    return 0


def run_alias(args: argparse.Namespace) -> int:
    from simulator.errors import InputError

    if args.table:
        from models.doe import Design, Factor, kankar2011_factors
        from models.rsm import PACKAGED_TABLES, resolve_table

        data, path = resolve_table(args.table)
        if path.resolve() == PACKAGED_TABLES["table4"].resolve() and not args.factors:
            factors = list(kankar2011_factors())
        else:
            if not args.factors:
                raise InputError("with --table give --factors A,B,C (the factor columns)")
            factors = []
            for n in [x.strip() for x in args.factors.split(",") if x.strip()]:
                if n not in data:
                    raise InputError(f"no column {n!r} in {args.table}")
                try:
                    col = [float(v) for v in data[n]]
                except (TypeError, ValueError):
                    raise InputError(f"column {n!r} is not numeric") from None
                if min(col) == max(col):
                    raise InputError(f"column {n!r} is constant")
                factors.append(Factor(n, min(col), max(col)))
        import numpy as np

        design = Design.from_natural(str(path), factors, np.column_stack([data[f.name] for f in factors]))
    elif args.design:
        design = _make_design(args)
    else:
        raise InputError("give --design NAME or --table CSV")
    al = design.alias_structure(args.terms)
    bias = {}
    if al.full_rank:
        # What the fitted terms also carry: the omitted two-factor interactions (and squares, for a model
        # with squares), the classical alias list of a fractional factorial.
        from models.terms import parse_terms

        fitted, _ = parse_terms(args.terms, design.factor_names)
        omitted_spec = "quadratic" if any(max(e for _, e in t.powers) > 1 for t in fitted) else "2fi"
        omitted, _ = parse_terms(omitted_spec, design.factor_names)
        names = {t.name for t in fitted}
        omitted = [t for t in omitted if t.name not in names]
        if omitted:
            from models.doe import alias_matrix

            bias = alias_matrix(design.coded_columns(), fitted, omitted, design.factor_names)
    if args.json:
        d = al.to_dict()
        d.update(design=design.name, description=design.description, alias_matrix=bias, **design.info)
        print_json(d)
        return 0
    print(f"{design.name}: {design.description}")
    for k, v in design.info.items():
        if k == "defining_relation":
            print("defining relation: " + ", ".join(v))
    print(al.describe())
    from models.doe import alias_text

    lines = alias_text(bias)
    if lines:
        print("biases of the fitted terms by omitted terms (alias matrix):")
        print("\n".join(f"  {ln}" for ln in lines))
    return 0


def run_design(args: argparse.Namespace) -> int:
    from simulator.errors import InputError

    design = _make_design(args)
    values = design.coded if args.coded else design.natural
    if args.output:
        try:
            design.to_csv(args.output, coded=args.coded)
        except OSError as exc:
            raise InputError(f"cannot write {args.output}: {exc.strerror or exc}") from None
    if args.json:
        print_json({"design": design.name, "description": design.description, "units": "coded" if args.coded else "natural",
                    "factors": [f.to_dict() for f in design.factors], "runs": values.tolist(), **design.info})
        return 0
    print(f"{design.name}: {design.description}")
    for f in design.factors:
        print(f"  {f.describe()}")
    print(table([[i] + [float(v) for v in row] for i, row in enumerate(values, start=1)],
                ["run"] + design.factor_names))
    if args.output:
        print(f"wrote {args.output}")
    return 0


def run_plot(args: argparse.Namespace) -> int:
    from models.rsm import load_surface
    from monitor.report.plots import surface_plots

    surface = load_surface(args.model)
    paths = surface_plots(surface, args.out, _pairs(args.hold, "--hold"))
    if args.json:
        print_json({"plots": [str(p) for p in paths]})
    else:
        for p in paths:
            print(f"wrote {p}")
    return 0


def _floats(text: str, what: str) -> list[float]:
    from simulator.errors import InputError

    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise InputError(f"{what}: expected comma-separated numbers, got {text!r}") from None


def run_doe(args: argparse.Namespace) -> int:
    import json as _json

    from models import rigdoe
    from models.rsm import fit_surface
    from simulator.errors import InputError

    responses = list(rigdoe.RESPONSES) if not args.responses else [x.strip() for x in args.responses.split(",") if x.strip()]
    bad = [x for x in responses if x not in rigdoe.RESPONSES]
    if bad:
        raise InputError(f"unknown response(s) {bad}; choose from {', '.join(rigdoe.RESPONSES)}")
    if args.design == "type-size-speed":
        design = rigdoe.type_size_speed_design(_floats(args.widths, "--widths"), _floats(args.speeds, "--speeds"))
    else:
        if not args.terms:
            raise InputError("give --terms for this design (e.g. --terms \"A,B,C,D,A*D,B*D,C*D\")")
        design = _make_design(args)
    n_total = design.n_runs * args.replicates
    print(f"{design.name}: {design.description}; {n_total} simulations of {args.duration:g} s", file=sys.stderr)

    def progress(done, total, label):
        print(f"\r[{done}/{total}] {label[:60]:<60}", end="" if done < total else "\n", file=sys.stderr, flush=True)

    sensor = not args.no_sensor
    cache = args.cache
    table = rigdoe.run_design_on_rig(design, duration_s=args.duration, fs=args.fs, sensor=sensor,
                                     replicates=args.replicates, cache_dir=cache, workers=args.workers,
                                     progress=progress)
    if args.output:
        try:
            rigdoe.write_table(table, args.output)
        except OSError as exc:
            raise InputError(f"cannot write {args.output}: {exc.strerror or exc}") from None
    if args.output:
        from models.rsm import read_table

        # Fit what was written, so the artifact is exactly reproducible from the table file.
        table = read_table(args.output)
    result = {"design": design.name, "description": design.description, "runs": n_total, "table": args.output}
    if args.design == "type-size-speed":
        from models.rigsurface import fit_bundle
        from simulator.params import RigParameters

        params = RigParameters()
        conditions = {"fs": args.fs, "duration_s": args.duration, "sensor": sensor, "replicates": args.replicates,
                      "envelope_band_hz": list(rigdoe.ENVELOPE_BAND_HZ[sensor]), "bearing": params.bearing.name,
                      "rig_parameters": _json.loads(params.to_json()), "responses_version": rigdoe.RESPONSE_VERSION}
        bundle = fit_bundle(table, responses, conditions=conditions, data_source=args.output or "in-memory DOE",
                            design=design.description)
        if args.artifact:
            try:
                with open(args.artifact, "w", encoding="utf-8") as fh:
                    _json.dump(bundle, fh, indent=1)
                    fh.write("\n")
            except OSError as exc:
                raise InputError(f"cannot write {args.artifact}: {exc.strerror or exc}") from None
        summary = bundle["model_card"]["anova_summary"]
        result.update(artifact=args.artifact, summary=summary)
        if args.json:
            print_json(result)
            return 0
        rows = [(h, r, v["n_runs"], f"{v['r2']:.4f}", f"{v['adj_r2']:.4f}",
                 "—" if v["pred_r2"] is None else f"{v['pred_r2']:.4f}", f"{v['sd_log10']:.3f}",
                 f"{v['model_F']:.1f}", "—" if v["lack_of_fit_p"] is None else f"{v['lack_of_fit_p']:.2g}")
                for h, per in summary.items() for r, v in per.items()]
        print(f"{design.description}")
        print("per-type log10 surfaces: healthy " + "D, D^2" + "; defects S, D, S*D, S^2, D^2 (S spall width mm)")
        print(table_fmt(rows))
        for p in (args.output, args.artifact):
            if p:
                print(f"wrote {p}")
        return 0
    fits = {r: fit_surface(table, r, args.terms, list(design.factors), transform=args.transform,
                           data_source=args.output or "in-memory DOE") for r in responses}
    if args.json:
        result["fits"] = {r: s.to_dict() for r, s in fits.items()}
        print_json(result)
        return 0
    for r, s in fits.items():
        print(s.report())
        print()
    if args.output:
        print(f"wrote {args.output}")
    return 0


def table_fmt(rows):
    return table(rows, ["hypothesis", "response", "runs", "R²", "adj R²", "pred R²", "sd log10", "model F", "LOF p"])
