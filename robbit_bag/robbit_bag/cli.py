"""``robbit-bag VERB ...``: the bag tools, modelled on ``ros2 bag`` (which has no wheel here).

    robbit-bag info BAG [--json]                 what ros2 bag info says, plus QoS and losses
    robbit-bag reindex DIR                       rebuild a bag directory's metadata.yaml
    robbit-bag recover BAG [-o OUT]              truncated files (a killed recorder) made whole
    robbit-bag filter BAG -o OUT [--topics ...] [--exclude-topics ...] [--regex R]
                      [--exclude-regex R] [--start-offset S] [--duration S]
    robbit-bag convert BAG [BAG ...] -o OUT [--compression zstd|lz4|none]
                      [--max-bag-size BYTES] [--max-bag-duration S]    recompress, merge, split

BAG is an ``.mcap`` file or a rosbag2 bag directory (``metadata.yaml`` + ``<name>_N.mcap``, what
the recorder writes when it splits). ROS-free. Errors are one line on stderr and exit status 1.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from robbit_bag.reader import BagError
from robbit_bag.writer import COMPRESSIONS


def _non_negative(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f'{text}: must be a number >= 0')
    return value


def _size(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f'{text}: must be >= 0 bytes')
    return value


def parser() -> argparse.ArgumentParser:
    top = argparse.ArgumentParser(
        prog='robbit-bag',
        description='Inspect and rewrite Robbit bags (rosbag2-convention MCAP files and '
        'bag directories), as ros2 bag does.',
    )
    verbs = top.add_subparsers(dest='verb', required=True, metavar='VERB')

    info = verbs.add_parser('info', help='duration, times, size, per-topic counts, QoS, losses')
    info.add_argument('bag', metavar='BAG')
    info.add_argument('--json', action='store_true', help='print the figures as JSON')

    reindex = verbs.add_parser('reindex', help="rebuild a bag directory's metadata.yaml")
    reindex.add_argument('bag', metavar='DIR')

    recover = verbs.add_parser(
        'recover', help='rewrite truncated files (a killed recorder) as valid, indexed MCAP'
    )
    recover.add_argument('bag', metavar='BAG')
    recover.add_argument(
        '-o', '--output', help='file output (default <stem>-recovered.mcap); directories in place'
    )

    for name, text in (
        ('filter', 'copy chosen topics and a time window into a new bag'),
        ('convert', 'recompress, merge several bags into one, or split one'),
    ):
        verb = verbs.add_parser(name, help=text)
        verb.add_argument('bags', nargs='+' if name == 'convert' else 1, metavar='BAG')
        verb.add_argument(
            '-o', '--output', required=True, help='a .mcap file, or a bag directory (split)'
        )
        verb.add_argument('--compression', choices=sorted(COMPRESSIONS), default='zstd')
        verb.add_argument('--max-bag-size', type=_size, default=0, metavar='BYTES')
        verb.add_argument('--max-bag-duration', type=_non_negative, default=0.0, metavar='S')
        verb.add_argument('--overwrite', action='store_true', help='replace an existing output')
        verb.add_argument('--topics', nargs='+', default=[], metavar='TOPIC')
        verb.add_argument('--exclude-topics', nargs='+', default=[], metavar='TOPIC')
        verb.add_argument('-e', '--regex', default='', help='topics matching this (re.search)')
        verb.add_argument('-x', '--exclude-regex', default='')
        verb.add_argument(
            '--start-offset', type=_non_negative, default=0.0, metavar='S',
            help="from this many s after the bag's start",
        )  # fmt: skip
        verb.add_argument(
            '--duration', type=_non_negative, default=None, metavar='S', help='this many s long'
        )
    return top


def main(argv=None) -> int:
    args = parser().parse_args(sys.argv[1:] if argv is None else argv)
    try:
        return _run(args)
    except (BagError, ValueError, OSError) as error:
        print(f'robbit-bag {args.verb}: {error}', file=sys.stderr)
        return 1


def _run(args) -> int:
    if args.verb == 'info':
        from robbit_bag.info import bag_info, format_info

        info = bag_info(args.bag)
        print(json.dumps(info, indent=2) if args.json else format_info(info))
        return 0
    if args.verb == 'reindex':
        from robbit_bag.rewrite import reindex

        meta = reindex(args.bag)
        print(
            f'{args.bag}/metadata.yaml: {len(meta["relative_file_paths"])} files, '
            f'{meta["message_count"]} messages, '
            f'{len(meta["topics_with_message_count"])} topics'
        )
        return 0
    if args.verb == 'recover':
        from robbit_bag.rewrite import recover

        for path, what in recover(args.bag, args.output):
            print(f'{path}: {what}')
        return 0
    from robbit_bag.rewrite import rewrite, topic_selector

    keep = topic_selector(args.topics, args.exclude_topics, args.regex, args.exclude_regex)
    result = rewrite(
        args.bags,
        args.output,
        keep=keep,
        start_offset=args.start_offset,
        duration=args.duration,
        compression=args.compression,
        max_bag_size=args.max_bag_size,
        max_bag_duration=args.max_bag_duration,
        overwrite=args.overwrite,
        operation=args.verb,
    )
    listing = ', '.join(f'{t} {n}' for t, n in sorted(result['topics'].items())) or 'no topics'
    print(
        f'wrote {result["messages"]} messages to {result["output"]} '
        f'({result["files"]} file(s)): {listing}'
    )
    return 0


if __name__ == '__main__':
    sys.exit(main())
