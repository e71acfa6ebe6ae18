"""Arrow columns of rerun components, built directly, and the two native calls that send them.

Why this file touches rerun's private API: a MuJoCo trial sends ~20 entities (signals per
group, the car's transforms, the x-y path, metrics, the convergence chart, the error
surface). Through the SDK's public layers (`rr.send_columns`, `rr.log` with archetypes) the
Python work per call -- attrs converters, validation, exception context, batch conversion
-- costs as much as the native call itself, which put the recorder at 10 % of a MuJoCo run.
Here the Arrow arrays are built once per trial with pyarrow and handed to the two native
functions those public calls end in (`rerun_bindings.send_arrow_chunk`,
`rerun_bindings.log_arrow_msg`). Every builder states the public call whose data it
reproduces, and tests/test_recording.py checks the builders against the SDK's own
arrays, so a change of the SDK's Arrow types fails a test instead of writing a file the
viewer misreads. This is the only module that imports `rerun_bindings`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun_bindings

# The SDK's TensorData converter costs ~0.3 ms a call (attrs converters, casts); a run logs
# up to three per trial. This builds the same Arrow array directly (a test checks it equals
# the SDK's); it is logged through log_static.
_TENSOR_TYPE = rr.components.TensorDataBatch._ARROW_DATATYPE
_BUFFER_TYPE = _TENSOR_TYPE.field("buffer").type  # dense union over element types
_EMPTY_CHILDREN = [pa.nulls(0, type=f.type) for f in _BUFFER_TYPE]
_UNION_CODE = {
    np.dtype(np.float32): [f.name for f in _BUFFER_TYPE].index("F32"),
    np.dtype(np.float64): [f.name for f in _BUFFER_TYPE].index("F64"),
}

# constant parts of the array, built once: union type id and offset buffers (one element),
# the dimension-name arrays by names, the struct's field types
_UNION_BUFFERS = {
    code: [None, pa.py_buffer(np.int8([code]).tobytes()), pa.py_buffer(np.int32([0]).tobytes())]
    for code in _UNION_CODE.values()
}
_SHAPE_TYPE = _TENSOR_TYPE.field("shape").type
_NAMES_TYPE = _TENSOR_TYPE.field("names").type
_TENSOR_FIELDS = list(_TENSOR_TYPE)
_DIM_NAMES: dict[tuple[str, ...] | None, pa.Array] = {}


def tensor_arrow(values: np.ndarray, names: Sequence[str] | None = None) -> pa.Array:
    """One TensorData (float32 or float64 array of any shape) as the SDK's Arrow array."""
    flat = np.ascontiguousarray(values).ravel()
    code = _UNION_CODE[flat.dtype]
    child = pa.ListArray.from_arrays(
        pa.array(np.array([0, len(flat)], np.int32)), pa.array(flat), type=_BUFFER_TYPE[code].type
    )
    children = list(_EMPTY_CHILDREN)
    children[code] = child
    buffer = pa.Array.from_buffers(
        type=_BUFFER_TYPE, length=1, buffers=_UNION_BUFFERS[code], children=children
    )
    shape = pa.ListArray.from_arrays(
        pa.array(np.array([0, np.ndim(values)], np.int32)),
        pa.array(np.asarray(np.shape(values), np.uint64)),
        type=_SHAPE_TYPE,
    )
    key = tuple(names) if names is not None else None
    dims = _DIM_NAMES.get(key)
    if dims is None:
        dims = _DIM_NAMES[key] = pa.array(
            [list(key) if key is not None else None], type=_NAMES_TYPE
        )
    return pa.StructArray.from_arrays([shape, dims, buffer], fields=_TENSOR_FIELDS)


# descriptors and constant batches, built once
SERIES_COLORS = rr.SeriesLines.descriptor_colors()
BAR_VALUES = rr.BarChart.descriptor_values()
BAR_ABSCISSA = rr.BarChart.descriptor_abscissa()
_BAR_COLOR = rr.components.ColorBatch([(120, 170, 230)]).described(rr.BarChart.descriptor_color())
BAR_COLOR_DESC, BAR_COLOR_ARROW = _BAR_COLOR.component_descriptor(), _BAR_COLOR.as_arrow_array()
SCALARS = rr.Scalars.descriptor_scalars()
SERIES_WIDTHS = rr.SeriesLines.descriptor_widths()
SERIES_NAMES = rr.SeriesLines.descriptor_names()
TEXT = rr.TextDocument.descriptor_text()
_TEXT_TYPE = rr.components.TextBatch._ARROW_DATATYPE
_MARKDOWN = rr.components.MediaTypeBatch("text/markdown").described(
    rr.TextDocument.descriptor_media_type()
)
MEDIA_DESC, MARKDOWN_ARROW = _MARKDOWN.component_descriptor(), _MARKDOWN.as_arrow_array()


def text_arrow(text: str) -> pa.Array:
    """The Text of rr.TextDocument(text) as its Arrow array (a log of one per trial)."""
    return pa.array([text], type=_TEXT_TYPE)


_SCALARS_TYPE = pa.list_(pa.float64())


_OFFSETS: dict[tuple[int, int], pa.Array] = {}  # (rows, channels) -> list offsets


def scalars_arrow(values: np.ndarray) -> pa.Array:
    """Scalars (rows, channels) as the Arrow column rr.Scalars.columns(scalars=values)
    sends (a list of `channels` float64 per row), built directly; the offsets of a shape
    are built once (every trial of a run has the same)."""
    values = np.asarray(values, float)
    shape = values.shape
    offsets = _OFFSETS.get(shape)
    if offsets is None:
        rows, channels = shape
        offsets = pa.array(np.arange(0, rows * channels + 1, channels, dtype=np.int32))
        if len(_OFFSETS) < 64:
            _OFFSETS[shape] = offsets
    return pa.ListArray.from_arrays(offsets, pa.array(values.ravel()), type=_SCALARS_TYPE)


_FIRST_ROW: dict[tuple[int, int], list] = {}  # (rows, n) -> validity and offset buffers


def first_row_column(values: pa.Array, rows: int) -> pa.Array:
    """A component column of `rows` rows holding the batch `values` on row 0 and nothing
    (null: not logged) on the others -- a style logged once, with the first sample, in the
    same chunk as the data it styles. Row 0 is what rr.send_columns sends for a component
    column partitioned as [len(values)]; the null rows are how a chunk stores "no value at
    this row" (an empty list would be a logged empty batch). Built from its buffers (the
    validity bitmap and offsets of a shape once), not with `mask=`, which imports
    pyarrow.compute (~40 ms) on first use."""
    key = (rows, len(values))
    buffers = _FIRST_ROW.get(key)
    if buffers is None:
        valid = np.zeros(rows, bool)
        valid[:1] = True
        offsets = np.full(rows + 1, len(values), np.int32)
        offsets[0] = 0
        buffers = [
            pa.py_buffer(np.packbits(valid, bitorder="little").tobytes()),
            pa.py_buffer(offsets.tobytes()),
        ]
        if len(_FIRST_ROW) < 256:
            _FIRST_ROW[key] = buffers
    return pa.Array.from_buffers(
        pa.list_(values.type), rows, buffers, null_count=max(rows - 1, 0), children=[values]
    )


_TRANSFORM_COLUMNS = list(
    rr.Transform3D.columns(translation=np.zeros((1, 3)), quaternion=[[0.0, 0.0, 0.0, 1.0]])
)
_TRANSLATION, _QUATERNION = (c.component_descriptor() for c in _TRANSFORM_COLUMNS)
_TRANSLATION_TYPE, _QUATERNION_TYPE = (c.as_arrow_array().type for c in _TRANSFORM_COLUMNS)


_ROW_OFFSETS: dict[int, pa.Array] = {}  # rows -> offsets of one item per row


def transform_arrow(translation: np.ndarray, quaternion: np.ndarray) -> dict:
    """Transform3D columns, one row per sample, of translations (S, 3) and quaternions
    (S, 4) x, y, z, w: what rr.Transform3D.columns(translation=, quaternion=) sends."""
    rows = len(translation)
    offsets = _ROW_OFFSETS.get(rows)
    if offsets is None:  # the same for every trial of a run
        offsets = pa.array(np.arange(rows + 1, dtype=np.int32))
        if len(_ROW_OFFSETS) < 64:
            _ROW_OFFSETS[rows] = offsets
    out = {}
    for desc, kind, values in (
        (_TRANSLATION, _TRANSLATION_TYPE, translation),
        (_QUATERNION, _QUATERNION_TYPE, quaternion),
    ):
        values = np.asarray(values, np.float32)
        inner = pa.FixedSizeListArray.from_arrays(pa.array(values.ravel()), type=kind.value_type)
        out[desc] = pa.ListArray.from_arrays(offsets, inner, type=kind)
    return out


_STRIPS = {  # dimension -> (archetype, strips type)
    2: (rr.LineStrips2D, rr.components.LineStrip2DBatch._ARROW_DATATYPE),
    3: (rr.LineStrips3D, rr.components.LineStrip3DBatch._ARROW_DATATYPE),
}


_STRIP_STYLE: dict[tuple, dict] = {}  # (dim, rgb, radius) -> radii and colour arrays


def strip_arrow(points: np.ndarray, rgb: tuple[int, int, int], radius: float) -> dict:
    """One line strip through points (N, 2) or (N, 3), opaque colour rgb, radius: what
    rr.LineStrips2D / rr.LineStrips3D([points], colors=[rgb], radii=[radius]) logs."""
    points = np.asarray(points, np.float32)
    dim = points.shape[1]
    arch, kind = _STRIPS[dim]
    inner = pa.FixedSizeListArray.from_arrays(pa.array(points.ravel()), type=kind.value_type)
    offsets = pa.array(np.array([0, len(points)], np.int32))
    style = _STRIP_STYLE.get((dim, rgb, radius))
    if style is None:  # one per trial colour and radius: built once
        r, g, b = rgb
        style = {
            arch.descriptor_radii(): pa.array([radius], pa.float32()),
            arch.descriptor_colors(): pa.array(
                [(r << 24) | (g << 16) | (b << 8) | 0xFF], pa.uint32()
            ),
        }
        if len(_STRIP_STYLE) < 4096:
            _STRIP_STYLE[(dim, rgb, radius)] = style
    return {arch.descriptor_strips(): pa.ListArray.from_arrays(offsets, inner, type=kind), **style}


def tinted(components: dict, rgba: tuple[int, int, int, int]) -> dict:
    """Component arrays with every colour column (`...:colors`, `...:vertex_colors`) set to
    one colour rgba (0..255), the others as they are (a prebuilt shape, recoloured)."""
    r, g, b, a = rgba
    packed = (r << 24) | (g << 16) | (b << 8) | a
    out = {}
    for desc, arr in components.items():
        if str(desc.component).endswith("colors"):
            arr = pa.array(np.full(len(arr), packed, np.uint32), type=arr.type)
        out[desc] = arr
    return out


def _components(archetype: object) -> dict:
    """Descriptor -> Arrow array of every component batch the SDK builds for an archetype."""
    return {b.component_descriptor(): b.as_arrow_array() for b in archetype.as_component_batches()}


_DEPTH = _components(
    rr.DepthImage(np.zeros((1, 1), np.float32), meter=1.0, colormap="Viridis", depth_range=[0, 1])
)
_DEPTH_BUFFER, _DEPTH_FORMAT, _DEPTH_RANGE = (
    rr.DepthImage.descriptor_buffer(),
    rr.DepthImage.descriptor_format(),
    rr.DepthImage.descriptor_depth_range(),
)
_FORMAT_FIELDS = list(_DEPTH[_DEPTH_FORMAT].type)
_F32_CODE = _DEPTH[_DEPTH_FORMAT].field("channel_datatype")  # the SDK's code of float32


def depth_image_arrow(values: np.ndarray, depth_range: tuple[float, float], constant: dict) -> dict:
    """rr.DepthImage(values, depth_range=depth_range, **options) for a float32 image
    (H, W): the buffer, format and range built directly, the other components (meter,
    colormap) from `constant` = depth_image_constant(**options)."""
    values = np.ascontiguousarray(values, np.float32)
    h, w = values.shape
    raw = np.frombuffer(values.tobytes(), np.uint8)
    out = dict(constant)
    out[_DEPTH_BUFFER] = pa.ListArray.from_arrays(
        pa.array(np.array([0, raw.size], np.int32)), pa.array(raw), type=_DEPTH[_DEPTH_BUFFER].type
    )
    out[_DEPTH_FORMAT] = pa.StructArray.from_arrays(
        [
            pa.array([w], pa.uint32()),
            pa.array([h], pa.uint32()),
            pa.nulls(1, pa.uint8()),
            pa.nulls(1, pa.uint8()),
            _F32_CODE,
        ],
        fields=_FORMAT_FIELDS,
    )
    out[_DEPTH_RANGE] = pa.FixedSizeListArray.from_arrays(
        pa.array(np.asarray(depth_range, np.float64)), type=_DEPTH[_DEPTH_RANGE].type
    )
    return out


def depth_image_constant(**options: object) -> dict:
    """The components of rr.DepthImage(..., **options) other than buffer, format and range."""
    parts = _components(rr.DepthImage(np.zeros((1, 1), np.float32), depth_range=[0, 1], **options))
    return {d: a for d, a in parts.items() if d not in (_DEPTH_BUFFER, _DEPTH_FORMAT, _DEPTH_RANGE)}


_POINTS_POSITIONS, _POINTS_LABELS = (
    rr.Points2D.descriptor_positions(),
    rr.Points2D.descriptor_labels(),
)
_POSITIONS_TYPE = _components(rr.Points2D([[0.0, 0.0]]))[_POINTS_POSITIONS].type


def labelled_points_arrow(positions: np.ndarray, labels: Sequence[str], constant: dict) -> dict:
    """rr.Points2D(positions, labels=labels, **options): positions (N, 2) and labels built
    directly, the other components from `constant` = points_constant(**options)."""
    pts = np.asarray(positions, np.float32).reshape(-1, 2)
    out = dict(constant)
    out[_POINTS_POSITIONS] = pa.FixedSizeListArray.from_arrays(
        pa.array(pts.ravel()), type=_POSITIONS_TYPE
    )
    out[_POINTS_LABELS] = pa.array(list(labels), pa.string())
    return out


def points_constant(**options: object) -> dict:
    """The components of rr.Points2D(..., **options) other than positions and labels."""
    parts = _components(rr.Points2D([[0.0, 0.0]], labels=["x"], **options))
    return {d: a for d, a in parts.items() if d not in (_POINTS_POSITIONS, _POINTS_LABELS)}


def time_column(t: np.ndarray) -> rr.TimeColumn:
    """The `time` index (duration) for times t (S,) s, rounded to whole ns (the SDK
    truncates, so 0.29 s would become 289999999 ns)."""
    return rr.TimeColumn("time", duration=np.round(np.asarray(t) * 1e9).astype("timedelta64[ns]"))


# -- the two native calls ---------------------------------------------------------------
# rec.send_columns / rec.log with prebuilt Arrow arrays end in these two calls.


def send_chunk(recording: object, entity: str, timelines: dict[str, pa.Array], components: dict):
    """What rec.send_columns(entity, ...) sends: equal-length index and component columns
    (Arrow arrays; components keyed by ComponentDescriptor). recording: rec.to_native()."""
    rerun_bindings.send_arrow_chunk(
        entity, timelines=timelines, components=components, recording=recording
    )


def log_static(recording: object, entity: str, components: dict) -> None:
    """What rec.log(entity, batches, static=True) logs (Arrow arrays by descriptor)."""
    rerun_bindings.log_arrow_msg(entity, components=components, static_=True, recording=recording)
