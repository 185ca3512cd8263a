"""Reader and writer of OptiTrack Motive CSV exports (format 1.2x), ROS-free.

Layout (docs/hardware.md)::

    Format Version,1.23,Take Name,<name>,...,Export Frame Rate,250.000000,...,
        Rotation Type,Quaternion,Length Units,Millimeters,Coordinate Space,Global
    (blank)
    ,Type,Rigid Body,Rigid Body,...,Rigid Body Marker,...,Marker,...
    ,Name,<body>,...
    ,ID,<id>,...
    ,Parent,...                                   (only in some 1.24/1.25 exports)
    ,,Rotation,Rotation,Rotation,Rotation,Position,Position,Position,Mean Marker Error,...
    Frame,Time (Seconds),X,Y,Z,W,X,Y,Z,,...
    0,0.000000,qx,qy,qz,qw,x,y,z,err,...

The heading rows are found by content, not by line number (the Parent row is optional); only
`Type == Rigid Body` columns with Rotation/Position components make a pose. Blank or NaN cells
(occlusion) mark the frame invalid for that body. Anything else that is not a finite number, a
frame number that is not an integer, and times that do not increase are refused with a
ValueError naming the file, the line and the column: an export that says one thing and holds
another is damaged, and a replay of it would be wrong without a word. Positions are scaled to
metres by `Length Units`; rotations must be quaternions. Axes stay as exported:
`MotiveTake.world_track` maps a Y-up export (Motive's default) to the Z-up `world` frame
(mocap_frames.y_up_to_z_up).

`write_motive_csv` writes the same layout from world-frame poses; the tests use it to make a
small export of their own.
"""

from __future__ import annotations

from collections.abc import Mapping
import csv
from dataclasses import dataclass, field
import math
import os

import numpy as np

from .mocap_frames import y_up_to_z_up, z_up_to_y_up

LENGTH_UNITS = {'meters': 1.0, 'centimeters': 1e-2, 'millimeters': 1e-3}
UP_AXES = ('y', 'z')


@dataclass
class RigidBodyTrack:
    """One rigid body's poses. positions [m] (N, 3), quaternions (x, y, z, w) (N, 4)."""

    name: str
    body_id: str
    frames: np.ndarray
    times: np.ndarray
    positions: np.ndarray
    quaternions: np.ndarray
    valid: np.ndarray


@dataclass
class MotiveTake:
    """A parsed export: the header line's key/value pairs and the rigid-body tracks."""

    info: dict[str, str]
    length_scale: float
    rigid_bodies: dict[str, RigidBodyTrack] = field(default_factory=dict)
    source: str = ''  # the file it was read from (for messages)

    @property
    def format_version(self) -> str:
        return self.info.get('Format Version', '')

    @property
    def frame_rate(self) -> float:
        """Export frame rate [Hz] (capture rate if the export rate is missing; 0 if neither)."""
        for key in ('Export Frame Rate', 'Capture Frame Rate'):
            if key in self.info:
                try:
                    rate = float(self.info[key])
                except ValueError:
                    rate = math.nan
                if not (math.isfinite(rate) and rate >= 0):
                    raise ValueError(
                        f'{self.source or "export"}: line 1: {key} {self.info[key]!r} is not a '
                        'frame rate [Hz]'
                    )
                return rate
        return 0.0

    def body(self, name: str = '') -> RigidBodyTrack:
        """The track of rigid body `name`, or the first one when name is empty."""
        if not self.rigid_bodies:
            raise ValueError('the export contains no rigid body')
        if not name:
            return next(iter(self.rigid_bodies.values()))
        if name not in self.rigid_bodies:
            raise ValueError(
                f'no rigid body {name!r} in the export; found: {", ".join(self.rigid_bodies)}'
            )
        return self.rigid_bodies[name]

    def world_track(self, name: str = '', up_axis: str = 'y') -> RigidBodyTrack:
        """The track of `name` in the Z-up world frame; up_axis is the export's up axis."""
        track = self.body(name)
        if up_axis not in UP_AXES:
            raise ValueError(f'up_axis must be one of {UP_AXES}, got {up_axis!r}')
        if up_axis == 'z':
            return track
        positions = np.full_like(track.positions, np.nan)
        quaternions = np.full_like(track.quaternions, np.nan)
        for i in np.flatnonzero(track.valid):
            positions[i], quaternions[i] = y_up_to_z_up(track.positions[i], track.quaternions[i])
        return RigidBodyTrack(
            track.name,
            track.body_id,
            track.frames,
            track.times,
            positions,
            quaternions,
            track.valid.copy(),
        )


def _header_info(row: list[str]) -> dict[str, str]:
    cells = [c.strip() for c in row]
    while cells and not cells[-1]:
        cells.pop()
    return {cells[i]: cells[i + 1] for i in range(0, len(cells) - 1, 2) if cells[i]}


def _length_scale(info: Mapping[str, str], length_unit: str) -> float:
    unit = length_unit or info.get('Length Units', 'Meters')
    aliases = {'m': 'meters', 'cm': 'centimeters', 'mm': 'millimeters'}
    key = aliases.get(unit.strip().lower(), unit.strip().lower())
    if key not in LENGTH_UNITS:
        raise ValueError(f'unknown length unit {unit!r}; known: Meters, Centimeters, Millimeters')
    return LENGTH_UNITS[key]


def _number(cell: str) -> float | None:
    """A cell's value: NaN for a blank or NaN cell (occlusion), None if it is no number."""
    cell = cell.strip()
    if not cell:
        return math.nan
    try:
        value = float(cell)
    except ValueError:
        return None
    if math.isinf(value):
        return None
    return value


def _read_rows(path) -> tuple[list[list[str]], list[int]]:
    """The CSV rows and the file line each starts on; ValueError naming the file if it is
    not UTF-8 text or not CSV."""
    rows, lines = [], []
    try:
        with open(path, newline='', encoding='utf-8-sig') as handle:
            reader = csv.reader(handle)
            line = 1
            for row in reader:
                rows.append(row)
                lines.append(line)
                line = reader.line_num + 1
    except UnicodeDecodeError as error:
        raise ValueError(
            f'{path}: not a text file (byte {error.start}: {error.reason}); a Motive CSV '
            'export is UTF-8 text'
        ) from None
    except csv.Error as error:
        raise ValueError(f'{path}: line {line}: not CSV ({error})') from None
    return rows, lines


def read_motive_csv(path: str | os.PathLike, length_unit: str = '') -> MotiveTake:
    """Parse a Motive CSV export. length_unit overrides the header ('m', 'cm', 'mm').

    Raises ValueError with the reason when the file is not a usable export.
    """
    rows, lines = _read_rows(path)
    if not rows:
        raise ValueError(f'{path}: empty file, not a Motive CSV export')
    if not rows[0] or rows[0][0].strip() != 'Format Version':
        raise ValueError(
            f'{path}: not a Motive CSV export (line 1 is not the "Format Version" header line)'
        )
    info = _header_info(rows[0])
    rotation_type = info.get('Rotation Type', 'Quaternion')
    if rotation_type.lower() != 'quaternion':
        raise ValueError(
            f'{path}: Rotation Type is {rotation_type!r}; export with Rotation Type Quaternion'
        )
    try:
        scale = _length_scale(info, length_unit)
    except ValueError as error:
        raise ValueError(f'{path}: {error}') from None

    headings: dict[str, list[str]] = {}
    axis_row = None
    for index, row in enumerate(rows[1:], start=1):
        if len(row) > 1 and row[0].strip() == '' and row[1].strip() in ('Type', 'Name', 'ID'):
            headings[row[1].strip()] = [c.strip() for c in row]
        if len(row) > 1 and row[0].strip() == 'Frame':
            axis_row = index
            break
    if axis_row is None or 'Type' not in headings or 'Name' not in headings:
        raise ValueError(f'{path}: missing the Type/Name heading rows or the Frame,Time row')
    axes = [c.strip() for c in rows[axis_row]]
    components = [c.strip() for c in rows[axis_row - 1]]
    width = len(axes)

    def cell(heading: list[str], j: int) -> str:
        return heading[j] if j < len(heading) else ''

    # (body name) -> {'Rotation': {axis: column}, 'Position': {...}}, in file order
    columns: dict[str, dict[str, dict[str, int]]] = {}
    ids: dict[str, str] = {}
    for j in range(2, width):
        if cell(headings['Type'], j) != 'Rigid Body':
            continue
        component, axis = cell(components, j), axes[j]
        if component not in ('Rotation', 'Position') or axis not in ('X', 'Y', 'Z', 'W'):
            continue
        name = cell(headings['Name'], j)
        columns.setdefault(name, {'Rotation': {}, 'Position': {}})[component][axis] = j
        ids.setdefault(name, cell(headings.get('ID', []), j))

    data, data_lines = [], []
    for row, line in zip(rows[axis_row + 1 :], lines[axis_row + 1 :], strict=True):
        if row and row[0].strip():
            data.append(row)
            data_lines.append(line)
    n = len(data)
    frames = np.zeros(n, dtype=np.int64)
    times = np.zeros(n)
    for i, (row, line) in enumerate(zip(data, data_lines, strict=True)):
        frame = _number(row[0])
        if frame is None or not math.isfinite(frame) or frame != int(frame):
            raise ValueError(
                f'{path}: line {line}: frame number {row[0].strip()!r} is not an integer'
            )
        time = _number(row[1]) if len(row) > 1 else math.nan
        if time is None or not math.isfinite(time):
            cell_text = row[1].strip() if len(row) > 1 else ''
            raise ValueError(f'{path}: line {line}: time {cell_text!r} is not a number [s]')
        if i and time <= times[i - 1]:
            raise ValueError(
                f'{path}: line {line}: time {time:g} s does not come after {times[i - 1]:g} s '
                f'(line {data_lines[i - 1]}): times must increase'
            )
        frames[i], times[i] = int(frame), time

    def numbers(row: list[str], line: int, cols: list[int], name: str, what: str) -> list:
        values = []
        for j in cols:
            value = _number(row[j]) if j < len(row) else math.nan
            if value is None:
                raise ValueError(
                    f'{path}: line {line}, column {j + 1} ({name} {what} '
                    f'{axes[j]}): {row[j].strip()!r} is not a number'
                )
            values.append(value)
        return values

    take = MotiveTake(info=info, length_scale=scale, source=os.fspath(path))
    take.frame_rate  # noqa: B018 - a frame rate that is no number is refused here, named
    for name, parts in columns.items():
        rot, pos = parts['Rotation'], parts['Position']
        if set(rot) != {'X', 'Y', 'Z', 'W'} or set(pos) != {'X', 'Y', 'Z'}:
            continue  # an Euler or incomplete body; not a pose
        rot_cols = [rot[a] for a in 'XYZW']
        pos_cols = [pos[a] for a in 'XYZ']
        quaternions = np.full((n, 4), np.nan)
        positions = np.full((n, 3), np.nan)
        for i, (row, line) in enumerate(zip(data, data_lines, strict=True)):
            quaternions[i] = numbers(row, line, rot_cols, name, 'Rotation')
            positions[i] = numbers(row, line, pos_cols, name, 'Position')
        positions *= scale
        valid = ~(np.isnan(quaternions).any(axis=1) | np.isnan(positions).any(axis=1))
        norms = np.linalg.norm(np.where(valid[:, None], quaternions, 1.0), axis=1)
        valid &= norms > 1e-9
        quaternions[valid] /= norms[valid, None]
        take.rigid_bodies[name] = RigidBodyTrack(
            name, ids[name], frames, times, positions, quaternions, valid
        )
    return take


def write_motive_csv(
    path: str | os.PathLike,
    times,
    bodies: Mapping[str, tuple],
    *,
    frame_rate: float,
    length_units: str = 'Millimeters',
    up_axis: str = 'y',
    take_name: str = 'robbit',
    format_version: str = '1.23',
    parent_row: bool = False,
    extra_marker: bool = True,
) -> None:
    """Write a Motive-style export of world-frame (Z-up) poses.

    bodies: name -> (positions [m] (N, 3), quaternions (x, y, z, w) (N, 4)[, valid (N,)]);
    invalid frames are written as blank cells, like an occlusion. up_axis 'y' writes Motive's
    default Y-up axes. extra_marker adds a `Marker` column group that readers must skip.
    """
    if up_axis not in UP_AXES:
        raise ValueError(f'up_axis must be one of {UP_AXES}, got {up_axis!r}')
    scale = _length_scale({}, length_units)
    times = np.asarray(times, dtype=float)
    n = len(times)
    info = [
        ('Format Version', format_version),
        ('Take Name', take_name),
        ('Capture Frame Rate', f'{frame_rate:.6f}'),
        ('Export Frame Rate', f'{frame_rate:.6f}'),
        ('Capture Start Time', '2024-01-01 12.00.00.000 P.M.'),
        ('Total Frames in Take', str(n)),
        ('Total Exported Frames', str(n)),
        ('Rotation Type', 'Quaternion'),
        ('Length Units', length_units),
        ('Coordinate Space', 'Global'),
    ]
    types, comps, axes = ['', 'Type'], ['', ''], ['Frame', 'Time (Seconds)']
    names, ids, parents = ['', 'Name'], ['', 'ID'], ['', 'Parent']
    body_rows = []
    for number, (name, spec) in enumerate(bodies.items(), start=1):
        positions = np.asarray(spec[0], dtype=float)
        quaternions = np.asarray(spec[1], dtype=float)
        valid = np.asarray(spec[2], dtype=bool) if len(spec) > 2 else np.ones(n, dtype=bool)
        if positions.shape != (n, 3) or quaternions.shape != (n, 4) or valid.shape != (n,):
            raise ValueError(f'body {name!r}: need positions (N, 3), quaternions (N, 4)')
        for component, letters in (('Rotation', 'XYZW'), ('Position', 'XYZ')):
            for letter in letters:
                types.append('Rigid Body')
                names.append(name)
                ids.append(str(number))
                parents.append('')
                comps.append(component)
                axes.append(letter)
        types.append('Rigid Body')
        names.append(name)
        ids.append(str(number))
        parents.append('')
        comps.append('Mean Marker Error')
        axes.append('')
        body_rows.append((positions, quaternions, valid))
    if extra_marker:
        for letter in 'XYZ':
            types.append('Marker')
            names.append('Unlabeled 1000')
            ids.append('1000')
            parents.append('')
            comps.append('Position')
            axes.append(letter)

    with open(path, 'w', newline='', encoding='utf-8') as handle:
        writer = csv.writer(handle, lineterminator='\n')
        writer.writerow([item for pair in info for item in pair])
        writer.writerow([])
        writer.writerow(types)
        writer.writerow(names)
        writer.writerow(ids)
        if parent_row:
            writer.writerow(parents)
        writer.writerow(comps)
        writer.writerow(axes)
        for i in range(n):
            row = [str(i), f'{times[i]:.6f}']
            for positions, quaternions, valid in body_rows:
                if not valid[i]:
                    row += [''] * 8
                    continue
                p, q = positions[i], quaternions[i]
                if up_axis == 'y':
                    p, q = z_up_to_y_up(p, q)
                row += [f'{v:.9f}' for v in q]
                row += [f'{v / scale:.9f}' for v in p]
                row.append('0.000150')
            if extra_marker:
                row += [f'{0.1 * i / scale:.6f}', '', '']
            writer.writerow(row)
