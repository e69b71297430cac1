"""
``ceva-bench plot BAG --out FILE.png``: the paper's Figure 13/14 view of a recorded run.

Top: valve lift (a) and velocity (b) of every engine cycle overlaid, time measured from the
cycle's rising servo command edge (``servo/command`` effort[0] crossing 6 V upwards), from
``valve/state`` (position / velocity of channel ``valve``), with the desired events marked
(``ecu/desired`` channels ``desired_open_sample`` / ``desired_close_sample``; without that topic,
Table 1's desired opening time 6 ms after the opening edge and closing time 5 ms after the
closing edge). Below, per cycle: timing error E_timing of eq (15) (``controller/status``
``e_timing_open_s`` / ``e_timing_close_s``), the compensation factor K (Table 2) and the
identified damping b_hat (``identifier/b_hat``); the cycles during which an injected fault
was active (``faults/active``) are shaded, one colour per fault. ``--compare BAG2`` overlays a
second bag (for example -3 degC against 40 degC, or open loop against the controller).
Missing topics leave their panel with a note instead of failing.
"""

import sys

COMMAND_ON_V = 6.0           # servo command "on" threshold [V] (12 V pulse, paper Fig. 13)
TABLE1_OPEN_S = 6e-3         # Table 1: desired valve opening time [s]
TABLE1_CLOSE_S = 5e-3        # Table 1: desired valve closing time [s]

SUFFIXES = {'state': 'valve/state', 'command': 'servo/command', 'status': 'controller/status',
            'b_hat': 'identifier/b_hat', 'desired': 'ecu/desired'}
#: ``--valve``: the engine signals that stand for them (docs/engine.md), one joint per valve.
ENGINE_SUFFIXES = {'state': 'engine/laser/lift', 'command': 'engine/servo/command'}
#: ``--valve``: K, E_timing and b_hat of every valve (optional in a bag).
ENGINE_STATUS_SUFFIX = 'engine/controller/status'
#: Published on change only (a healthy run's bag may not hold it): read for the fault shading.
FAULTS_SUFFIX = 'faults/active'


def _stamp(d, log_ns):
    """Header stamp in seconds (sample 0 of a lockstep run is stamped 0), else log time."""
    if 'header' not in d:
        return log_ns * 1e-9
    h = d['header'].get('stamp', {})
    return h.get('sec', 0) + h.get('nanosec', 0) * 1e-9


def _channel(d, name, field='position', default_index=0):
    names = d.get('name') or []
    values = d.get(field) or []
    idx = names.index(name) if name in names else (default_index if default_index is not None
                                                   else None)
    if idx is None or idx >= len(values):
        return None
    return values[idx]


def _one_valve(series, valve, topic):
    """Return an engine signal's messages reduced to ``valve``'s joint, named ``valve``."""
    from ceva_ros.recording.bagio import BagError
    from ceva_ros.recording.msgconv import select_joints
    out = []
    for ns, d in series:
        try:
            d = select_joints(d, valve)
        except KeyError as exc:
            raise BagError(f'--valve {valve}: {topic}: {exc.args[0]}') from None
        out.append((ns, dict(d, name=['valve'] * len(d['name']))))
    return out


def _engine_status(series):
    """Return one valve's ``engine/controller/status`` as ``controller/status``, ``b_hat``."""
    status, b_hat = [], []
    for ns, d in series:
        pos, vel, eff = d.get('position') or [0.0], d.get('velocity') or [0.0], \
            d.get('effort') or [0.0, 0.0]
        status.append((ns, dict(d, name=['K', 'e_timing_open_s', 'e_timing_close_s'],
                                position=[pos[0], eff[0], eff[-1]])))
        b_hat.append((ns, dict(d, name=['b_hat'], position=[vel[0]])))
    return status, b_hat


def load_run(bag, valve=None):
    """
    Read the signals of one run from a bag into arrays and per-cycle lists.

    Returns a dict: ``t``, ``lift``, ``velocity`` (valve/state), ``edges`` (rising command
    edge times), ``falls`` (falling edges), ``cycles`` (list of (t_rel_ms, lift_mm, vel_m_s)),
    ``desired`` (list of (open_ms, close_ms) relative to each cycle), ``per_cycle`` (dict of
    name -> list over cycles) and ``missing`` (suffixes absent from the bag).

    ``valve``: an engine's bag, one valve of it (``cyl2_intake1``): the lift is that valve's
    measured lift (``engine/laser/lift``), the command its servo command
    (``engine/servo/command``), and K, E_timing and b_hat come from that valve's joints of
    ``engine/controller/status``; the velocity panel stays empty.
    """
    import numpy as np
    from ceva_ros.recording.bagio import BagError
    from ceva_ros.recording.reading import find_topic, read_topics, topic_names
    names = topic_names(bag)
    suffixes = SUFFIXES if valve is None else dict.fromkeys(SUFFIXES, '') | ENGINE_SUFFIXES
    topics = {k: find_topic(names, s) if s else None for k, s in suffixes.items()}
    if valve is not None and not all(topics[k] for k in ENGINE_SUFFIXES):
        raise BagError(f"--valve {valve}: {bag} is not an engine's bag (no "
                       f'{" or ".join(ENGINE_SUFFIXES.values())})')
    data = read_topics(bag, [t for t in topics.values() if t])
    get = {k: (data[t] if t else []) for k, t in topics.items()}
    if valve is not None:
        for k in ENGINE_SUFFIXES:
            get[k] = _one_valve(get[k], valve, topics[k])
        status = find_topic(names, ENGINE_STATUS_SUFFIX)
        if status:
            get['status'], get['b_hat'] = _engine_status(
                _one_valve(read_topics(bag, [status])[status], valve, status))
            topics['status'] = topics['b_hat'] = status
    run = {'missing': [suffixes[k] or SUFFIXES[k] for k, t in topics.items()
                       if not t or not get[k]], 'topics': topics}
    faults_topic = find_topic(names, FAULTS_SUFFIX)
    run['fault_spans'] = _fault_spans(read_topics(bag, [faults_topic])[faults_topic]
                                      if faults_topic else [])

    state = get['state']
    t = np.array([_stamp(d, ns) for ns, d in state])
    lift = np.array([_channel(d, 'valve') or 0.0 for _, d in state])
    vel = np.array([_channel(d, 'valve', 'velocity') or 0.0 for _, d in state])
    run.update(t=t, lift=lift, velocity=vel)
    ts = float(np.median(np.diff(t))) if len(t) > 2 else 1e-3
    run['Ts'] = ts if ts > 0 else 1e-3

    cmd = get['command']
    ct = np.array([_stamp(d, ns) for ns, d in cmd])
    cv = np.array([(d.get('effort') or [0.0])[0] for _, d in cmd])
    on = cv > COMMAND_ON_V
    rises = ct[1:][on[1:] & ~on[:-1]] if len(ct) > 1 else np.array([])
    falls = ct[1:][~on[1:] & on[:-1]] if len(ct) > 1 else np.array([])
    if len(rises) == 0 and len(t):
        rises = np.array([t[0]])
    run.update(edges=rises, falls=falls)

    bounds = list(rises) + [np.inf]
    cycles = []
    for i in range(len(rises)):
        sel = (t >= bounds[i]) & (t < bounds[i + 1])
        cycles.append(((t[sel] - bounds[i]) * 1e3, lift[sel] * 1e3, vel[sel]))
    run['cycles'] = cycles

    desired = []
    des = get['desired']
    dt = np.array([_stamp(d, ns) for ns, d in des])
    status = get['status']
    st_t = np.array([_stamp(d, ns) for ns, d in status])
    for i, t0 in enumerate(rises):
        if len(des):
            j = int(np.searchsorted(dt, t0, side='right')) - 1
            d = des[max(j, 0)][1]
            o = _channel(d, 'desired_open_sample', default_index=None)
            c = _channel(d, 'desired_close_sample', default_index=None)
            edge = _channel(d, 'open_command_sample', default_index=None)
            if edge is not None:
                # Desired events relative to the desired opening command edge; the actual edge
                # came earlier (eq 14) by controller/status k_open samples.
                adv = 0.0
                if len(status):
                    m = int(np.searchsorted(st_t, t0, side='right')) - 1
                    a = _channel(status[max(m, 0)][1], 'k_open', default_index=None)
                    adv = a or 0.0
                base = (adv - edge) * run['Ts']
                desired.append((None if o is None else (o * run['Ts'] + base) * 1e3,
                                None if c is None else (c * run['Ts'] + base) * 1e3))
            else:  # sample indices are k of header.stamp = k * Ts
                desired.append((None if o is None else (o * run['Ts'] - t0) * 1e3,
                                None if c is None else (c * run['Ts'] - t0) * 1e3))
        else:
            nxt = falls[falls > t0]
            close = (nxt[0] - t0 + TABLE1_CLOSE_S) * 1e3 if len(nxt) else None
            desired.append((TABLE1_OPEN_S * 1e3, close))
    run['desired'] = desired
    run['desired_source'] = 'ecu/desired' if len(des) else 'Table 1'

    per_cycle = {}

    def last_in_cycle(series, key, value_of):
        st = np.array([_stamp(d, ns) for ns, d in series])
        values = []
        for i in range(len(rises)):
            sel = np.nonzero((st >= bounds[i]) & (st < bounds[i + 1]))[0]
            values.append(value_of(series[sel[-1]][1]) if len(sel) else np.nan)
        per_cycle[key] = np.array([np.nan if v is None else v for v in values], dtype=float)

    for key in ('e_timing_open_s', 'e_timing_close_s', 'K'):
        last_in_cycle(status, key, lambda d, k=key: _channel(d, k, default_index=None))
    last_in_cycle(get['b_hat'], 'b_hat', lambda d: _channel(d, 'b_hat'))
    run['per_cycle'] = per_cycle
    # the cycles during which each injected fault was active (faults/active)
    run['fault_cycles'] = {
        label: [i for i in range(len(rises)) if any(a < bounds[i + 1] and b > bounds[i]
                                                    for a, b in spans)]
        for label, spans in run['fault_spans'].items()}
    return run


def _fault_spans(messages):
    """
    Return ``{fault label: [(start, end) s]}`` from the ``faults/active`` messages of a bag.

    Every message is the whole set of faults one node has active from its stamp on (several
    nodes publish: the spans are per node, joined by label).
    """
    by_node = {}
    for ns, d in messages:
        t = _stamp(d, ns)
        statuses = d.get('status') or []
        node = (d.get('header') or {}).get('frame_id', '')
        by_node.setdefault(node, []).append((t, [s.get('name', '?') for s in statuses]))
    spans = {}
    for node, msgs in by_node.items():
        msgs.sort()
        open_ = {}
        for t, labels in msgs:
            for label in list(open_):
                if label not in labels:
                    spans.setdefault(label, []).append((open_.pop(label), t))
            for label in labels:
                open_.setdefault(label, t)
        for label, t0 in open_.items():
            spans.setdefault(label, []).append((t0, float('inf')))
    return spans


def plot_runs(bags, out, labels=None, max_cycles=60, title=None, valve=None):
    """
    Draw the Figure 13/14 view of one bag, or two overlaid (``--compare``); save to ``out``.

    ``valve``: one valve of an engine's bags (:func:`load_run`).
    """
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot as plt
    import numpy as np
    runs = [load_run(b, valve) for b in bags]
    labels = labels or [str(b).rstrip('/').split('/')[-1] for b in bags]
    fig = plt.figure(figsize=(10, 11), constrained_layout=True)
    grid = fig.add_gridspec(5, 1, height_ratios=[3, 3, 1.5, 1.2, 1.5])
    ax_lift, ax_vel = fig.add_subplot(grid[0]), fig.add_subplot(grid[1])
    ax_err, ax_k, ax_b = (fig.add_subplot(grid[i]) for i in (2, 3, 4))
    colors = ['tab:blue', 'tab:red']
    for r, (run, label) in enumerate(zip(runs, labels)):
        cycles = run['cycles']
        keep = range(len(cycles))
        if len(cycles) > max_cycles:
            keep = np.linspace(0, len(cycles) - 1, max_cycles).round().astype(int)
        cmap = plt.get_cmap('viridis')
        for n, i in enumerate(keep):
            tr, lf, vl = cycles[i]
            color = cmap(n / max(1, len(keep) - 1)) if len(runs) == 1 else colors[r]
            lab = label if n == 0 else None
            ax_lift.plot(tr, lf, color=color, lw=0.8, alpha=0.8, label=lab)
            ax_vel.plot(tr, vl, color=color, lw=0.8, alpha=0.8, label=lab)
        opens = [d[0] for d in run['desired'] if d[0] is not None]
        closes = [d[1] for d in run['desired'] if d[1] is not None]
        style = {'color': 'k' if len(runs) == 1 else colors[r], 'ls': '--', 'lw': 1.0}
        for ax in (ax_lift, ax_vel):
            if opens:
                ax.axvline(float(np.median(opens)), **style,
                           label=f'desired open ({run["desired_source"]})' if ax is ax_lift
                           else None)
            if closes:
                ax.axvline(float(np.median(closes)), **{**style, 'ls': ':'},
                           label=f'desired close ({run["desired_source"]})' if ax is ax_lift
                           else None)
        pc = run['per_cycle']
        x = np.arange(len(cycles))
        c = colors[r]
        ax_err.plot(x, pc['e_timing_open_s'] * 1e3, 'o-', ms=2, color=c, label=f'{label} open')
        ax_err.plot(x, pc['e_timing_close_s'] * 1e3, 's--', ms=2, color=c,
                    label=f'{label} close', alpha=0.7)
        ax_k.step(x, pc['K'], where='post', color=c, label=label)
        ax_b.plot(x, pc['b_hat'], '.-', ms=2, color=c, label=label)
        shades = plt.get_cmap('Pastel1')
        for n, (flabel, cyc) in enumerate(sorted(run['fault_cycles'].items())):
            for ax in (ax_err, ax_k, ax_b):
                for i in cyc:  # the cycles the injected fault was active in
                    ax.axvspan(i - 0.5, i + 0.5, color=shades(n % 9), alpha=0.5, lw=0,
                               label=f'fault {flabel}' if i == cyc[0] and ax is ax_err
                               else None)
        for ax, key in ((ax_lift, 'valve/state'), (ax_vel, 'valve/state'),
                        (ax_err, 'controller/status'), (ax_k, 'controller/status'),
                        (ax_b, 'identifier/b_hat')):
            if key in run['missing']:
                ax.text(0.02, 0.85 - 0.12 * r, f'{label}: no {key} in bag', color=c,
                        transform=ax.transAxes, fontsize=8)
    ax_lift.set_ylabel('lift [mm]')
    ax_lift.set_title(title or ('Valve position per engine cycle (Fig. 13a/14a)'
                                + (': ' + ' vs '.join(labels) if len(runs) > 1 else '')))
    ax_vel.set_ylabel('velocity [m/s]')
    ax_vel.set_xlabel('time from opening command edge [ms]')
    ax_err.set_ylabel('E_timing [ms]')
    ax_k.set_ylabel('K')
    ax_b.set_ylabel('b_hat [N s/m]')
    ax_b.set_xlabel('engine cycle')
    from matplotlib.ticker import MaxNLocator
    for ax in (ax_err, ax_k, ax_b):
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    for ax in (ax_lift, ax_vel, ax_err, ax_k, ax_b):
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc='upper right')
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return runs


#: Image formats ``--out`` may name (matplotlib's savefig formats).
FORMATS = ('png', 'svg', 'svgz', 'pdf', 'ps', 'eps', 'jpg', 'jpeg', 'tif', 'tiff', 'webp',
           'pgf', 'raw', 'rgba')


def check_args(args):
    """Check ``--out``, ``--labels`` and ``--max-cycles`` before any bag is read."""
    from pathlib import Path
    from ceva_ros import checks
    checks.number('--max-cycles', args.max_cycles, low=1)
    bags = [args.bag] + ([args.compare] if args.compare else [])
    if args.labels is not None and len(args.labels.split(',')) != len(bags):
        raise checks.UsageError(f'--labels {args.labels!r}: {len(args.labels.split(","))} '
                                f'label(s) for {len(bags)} bag(s)')
    suffix = Path(args.out).suffix.lower().lstrip('.')
    if suffix and suffix not in FORMATS:
        raise checks.UsageError(f'--out {args.out}: unknown image format {suffix!r} (one of '
                                f'{", ".join(FORMATS)})')
    checks.output_file('--out', args.out)
    for bag in bags:
        checks.not_inside('--out', args.out, 'BAG', bag)
    return bags


def _run(args):
    from ceva_ros.checks import one_line
    from ceva_ros import checks
    from ceva_ros.recording.bagio import BagError
    prog = 'ceva-bench plot'
    try:
        bags = check_args(args)
    except checks.ArgumentRefused as exc:
        return checks.refuse(prog, exc)
    # user text is drawn as is: a '$' would start matplotlib's mathtext
    labels = [t.replace('$', r'\$') for t in args.labels.split(',')] if args.labels else None
    title = args.title.replace('$', r'\$') if args.title else None
    try:
        checks.make_parent(args.out)
        runs = plot_runs(bags, args.out, labels=labels, max_cycles=args.max_cycles,
                         title=title, valve=args.valve)
    except BagError as exc:
        print(f'{prog}: error: {one_line(exc)}', file=sys.stderr)
        return 1
    except OSError as exc:
        print(f'{prog}: error: --out {args.out}: cannot write: {one_line(exc.strerror or exc)}',
              file=sys.stderr)
        return 1
    for bag, run in zip(bags, runs):
        note = f'; missing: {", ".join(run["missing"])}' if run['missing'] else ''
        print(f'{bag}: {len(run["cycles"])} cycles{note}')
    print(f'wrote {args.out}')
    return 0


def add_parser(sub):
    """Register the subcommand."""
    p = sub.add_parser('plot', help='Figure 13/14 view of a bag (lift, velocity, E_timing, K)')
    p.add_argument('bag', help='bag directory')
    p.add_argument('--out', required=True, help='image file to write (PNG, SVG, PDF)')
    p.add_argument('--compare', metavar='BAG2', help='overlay a second bag')
    p.add_argument('--labels', help='comma-separated legend labels of the bags')
    p.add_argument('--title', help='title of the top panel')
    p.add_argument('--max-cycles', type=int, default=60, help='cycles drawn at most per bag')
    p.add_argument('--valve', metavar='VALVE',
                   help="an engine's bag: this valve's lift and command (e.g. cyl2_intake1; "
                        'docs/engine.md)')
    p.set_defaults(func=_run)
