"""``ceva-bench bag info DIR`` (what ``ros2 bag info`` prints) and ``bag repair DIR``."""

import sys


def _info(args):
    from ceva_ros.recording.bagio import BagError
    from ceva_ros.recording.bagtools import bag_info_text
    try:
        sys.stdout.write(bag_info_text(args.bag))
    except BagError as exc:
        print(f'ceva-bench bag info: error: {exc}', file=sys.stderr)
        return 1
    return 0


def _repair(args):
    from ceva_ros.recording.bagio import BagError
    from ceva_ros.recording.bagtools import repair_bag
    try:
        result = repair_bag(args.bag, force=args.force, keep_original=args.keep_original)
    except BagError as exc:
        print(f'ceva-bench bag repair: error: {exc}', file=sys.stderr)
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
    verbs = p.add_subparsers(dest='verb', metavar='VERB')
    verbs.required = True
    info = verbs.add_parser('info', help='summary of a bag (as ros2 bag info)')
    info.add_argument('bag', help='bag directory')
    info.set_defaults(func=_info)
    repair = verbs.add_parser(
        'repair', help='write the missing metadata.yaml of a bag left by a killed recorder')
    repair.add_argument('bag', help='bag directory')
    repair.add_argument('--force', action='store_true',
                        help='rebuild metadata.yaml even if one exists')
    repair.add_argument('--keep-original', action='store_true',
                        help='keep an incomplete MCAP file as <file>.orig')
    repair.set_defaults(func=_repair)
