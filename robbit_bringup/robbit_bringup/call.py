"""``robbit-call SERVICE [TYPE] [VALUES]``: call a ROS service once and print the answer, as
``ros2 service call`` does (ros2cli has no wheel here).

    robbit-call /robbit/sim_node/pause
    robbit-call /robbit/sim_node/step_simulation "{steps: 1000}"
    robbit-call /replay/seek robbit_msgs/srv/Seek "{time: {sec: 12}}"

TYPE (``pkg/srv/Name``) is looked up in the graph when left out; VALUES is YAML (a mapping of
the request's fields, nested for nested messages). Exit status 0 when the call was answered
(whatever the answer says), 1 when it could not be made; errors are one line on stderr.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time

DISCOVERY_TIMEOUT = 10.0  # [s] wall time to find the service in the graph


class CallError(Exception):
    """A call that could not be made (no such service or type, bad values, no answer)."""


def service_class(type_name: str):
    parts = type_name.split('/')
    if len(parts) == 2:
        parts = [parts[0], 'srv', parts[1]]
    if len(parts) != 3 or parts[1] != 'srv':
        raise CallError(f'{type_name!r} is not a service type (pkg/srv/Name)')
    try:
        return getattr(importlib.import_module(f'{parts[0]}.srv'), parts[2])
    except (ImportError, AttributeError):
        raise CallError(f'service type {type_name} is not installed') from None


def fill(msg, values: dict, path: str = ''):
    """Set the fields of a message from a mapping (nested mappings for nested messages)."""
    fields = msg.get_fields_and_field_types()
    for key, value in values.items():
        if key not in fields:
            raise CallError(
                f'{type(msg).__name__} has no field {path}{key} (fields: {", ".join(fields)})'
            )
        current = getattr(msg, key)
        if isinstance(value, dict):
            fill(current, value, f'{path}{key}.')
            continue
        try:
            setattr(msg, key, type(current)(value) if isinstance(current, float) else value)
        except (TypeError, ValueError, AssertionError) as error:
            raise CallError(f'{path}{key}: {error}') from None
    return msg


def as_text(msg, indent: str = '') -> str:
    """A response as YAML-like lines (field: value), nested messages indented."""
    lines = []
    for name in msg.get_fields_and_field_types():
        value = getattr(msg, name)
        if hasattr(value, 'get_fields_and_field_types'):
            lines.append(f'{indent}{name}:')
            lines.append(as_text(value, indent + '  '))
        elif isinstance(value, str):
            lines.append(f'{indent}{name}: {value!r}')
        else:
            lines.append(f'{indent}{name}: {value}')
    return '\n'.join(line for line in lines if line)


def main(argv=None) -> int:
    import rclpy
    import yaml

    argv = sys.argv[1:] if argv is None else argv
    parser = argparse.ArgumentParser(
        prog='robbit-call', description='Call a ROS service once (as ros2 service call).'
    )
    parser.add_argument('service', metavar='SERVICE', help='e.g. /robbit/sim_node/pause')
    parser.add_argument('args', nargs='*', metavar='[TYPE] [VALUES]')
    parser.add_argument('--timeout', type=float, default=30.0, help='wait for the answer [s]')
    args = parser.parse_args(rclpy.utilities.remove_ros_args(['robbit-call', *argv])[1:])
    type_name, text = None, '{}'
    for item in args.args:
        if '/' in item and not item.lstrip().startswith('{'):
            type_name = item
        else:
            text = item
    try:
        values = yaml.safe_load(text) or {}
    except yaml.YAMLError as error:
        print(f'robbit-call: VALUES is not YAML: {error}', file=sys.stderr)
        return 1
    if not isinstance(values, dict):
        print('robbit-call: VALUES must be a mapping, e.g. "{steps: 10}"', file=sys.stderr)
        return 1
    rclpy.init(args=['robbit_call', *argv])
    node = rclpy.create_node('robbit_call')
    try:
        response = _call(node, args.service, type_name, values, args.timeout)
    except CallError as error:
        print(f'robbit-call: {error}', file=sys.stderr)
        return 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    print(as_text(response))
    return 0


def _call(node, service: str, type_name: str | None, values: dict, timeout: float):
    import rclpy

    end = time.monotonic() + DISCOVERY_TIMEOUT
    while type_name is None:
        found = dict(node.get_service_names_and_types())
        if service in found:
            type_name = found[service][0]
            break
        if time.monotonic() > end:
            raise CallError(
                f'no service {service} after {DISCOVERY_TIMEOUT:g} s (is the node running, in '
                'this ROS_DOMAIN_ID?)'
            )
        rclpy.spin_once(node, timeout_sec=0.1)
    srv = service_class(type_name)
    request = fill(srv.Request(), values)
    client = node.create_client(srv, service)
    if not client.wait_for_service(timeout_sec=DISCOVERY_TIMEOUT):
        raise CallError(f'service {service} [{type_name}] did not appear')
    future = client.call_async(request)
    rclpy.spin_until_future_complete(node, future, timeout_sec=timeout)
    if not future.done():
        raise CallError(f'no answer from {service} within {timeout:g} s')
    return future.result()


if __name__ == '__main__':
    sys.exit(main())
