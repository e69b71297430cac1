"""
``ceva-bench bag info DIR`` (what ``ros2 bag info`` prints) and ``bag repair DIR``.

``bag info`` tells a missing, empty, unclosed (the recorder did not close it), truncated and
corrupt bag apart (``ceva_ros.recording.baginfo.inspect_bag``): a bag that is not complete
prints the summary of what is readable on stdout, one line naming the bag and what is wrong on
stderr, and exits with status 1.
"""

import sys

from ceva_ros.checks import one_line


def _info(args):
    from ceva_ros.recording.bagio import BagError
    from ceva_ros.recording.baginfo import bag_info_text, inspect_bag, repair_hint
    found = inspect_bag(args.bag)
    try:
        text = bag_info_text(args.bag, found)
    except (BagError, OSError) as exc:
        print(f'ceva-bench bag info: error: {one_line(found.reason or exc)}', file=sys.stderr)
        return 1
    sys.stdout.write(text)
    if not found.ok:
        sys.stdout.flush()
        hint = repair_hint(found)
        print(f'ceva-bench bag info: error: {one_line(found.reason)}'
              + (f'; {hint}' if hint else ''), file=sys.stderr)
        return 1
    return 0


def _repair(args):
    from ceva_ros.recording.bagio import BagError
    from ceva_ros.recording.repair import repair_bag
    try:
        result = repair_bag(args.bag, force=args.force, keep_original=args.keep_original)
    except BagError as exc:
        print(f'ceva-bench bag repair: error: {one_line(exc)}', file=sys.stderr)
        return 1
    except OSError as exc:
        print(f'ceva-bench bag repair: error: {args.bag}: {one_line(exc.strerror or exc)}',
              file=sys.stderr)
        return 1
    what = 'rewrote the storage file and wrote' if result['rewritten'] else 'wrote'
    print(f'{args.bag}: {what} metadata.yaml ({result["messages"]} messages on '
          f'{len(result["topics"])} topics)')
    for name, count in sorted(result['topics'].items()):
        print(f'  {name}: {count}')
    return 0


def add_parser(sub):
    """Register ``bag info`` and ``bag repair``."""
    p = sub.add_parser('bag', help='bag tools: info, repair')
    verbs = p.add_subparsers(dest='verb', metavar='VERB', parser_class=type(p))
    verbs.required = True
    info = verbs.add_parser('info', help='summary of a bag (as ros2 bag info); exit 1 when '
                                         'it is missing, empty, unclosed, truncated or corrupt')
    info.add_argument('bag', help='bag directory')
    info.set_defaults(func=_info)
    repair = verbs.add_parser(
        'repair', help='write the missing metadata.yaml of a bag left by a killed recorder')
    repair.add_argument('bag', help='bag directory')
    repair.add_argument('--force', action='store_true',
                        help='rebuild metadata.yaml even if one exists (a truncated or corrupt '
                             'bag: keeps its readable messages)')
    repair.add_argument('--keep-original', action='store_true',
                        help='keep an incomplete MCAP file as <file>.orig')
    repair.set_defaults(func=_repair)
