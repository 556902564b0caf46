"""Arrays <-> parquet columns: per-frame vectors are fixed-size lists (LeRobot's layout)."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from mavp.data.errors import DatasetError

_SHAPE_KEY = b"mavp.shape"


def vector_column(values: np.ndarray) -> pa.FixedSizeListArray:
    """(T, D) array -> fixed-size list<dtype>[D] column of length T."""
    t, d = values.shape
    return pa.FixedSizeListArray.from_arrays(pa.array(np.ascontiguousarray(values).reshape(-1)), d)


def column_array(table: pa.Table, key: str, path: Path) -> np.ndarray:
    """A list column as a (T, D) array, a scalar column as (T,). mavp writes fixed-size lists;
    LeRobot's writer and `aggregate_datasets` write variable-size lists (`list<float>`), read
    alike where every row has the same length."""
    if key not in table.column_names:
        raise DatasetError(f"{path}: column {key!r} is missing")
    column = table.column(key).combine_chunks()
    if pa.types.is_fixed_size_list(column.type):
        flat = column.flatten().to_numpy(zero_copy_only=False)
        return flat.reshape(len(column), column.type.list_size)
    if pa.types.is_list(column.type) or pa.types.is_large_list(column.type):
        lengths = pc.list_value_length(column).to_numpy(zero_copy_only=False)
        if column.null_count or (len(lengths) and (lengths != lengths[0]).any()):
            raise DatasetError(f"{path}: column {key!r} has rows of different lengths or empty rows "
                               f"(lengths {sorted(set(lengths.tolist()))[:5]}, {column.null_count} null)")
        flat = column.flatten().to_numpy(zero_copy_only=False)
        return flat.reshape(len(column), int(lengths[0]) if len(lengths) else 0)
    return column.to_numpy(zero_copy_only=False)


def ground_truth_table(ground_truth: Mapping[str, np.ndarray], timestamps: np.ndarray) -> pa.Table:
    """Each (T, ...) array as a fixed-size list of its flattened frame; dtype kept, and the
    per-frame shape kept in the field's metadata."""
    t = len(timestamps)
    fields = [pa.field("timestamp", pa.float64()), pa.field("frame_index", pa.int64())]
    arrays = [pa.array(timestamps, pa.float64()), pa.array(np.arange(t), pa.int64())]
    for key, values in ground_truth.items():
        flat = values.reshape(t, -1)
        column = vector_column(flat)
        arrays.append(column)
        fields.append(pa.field(key, column.type,
                               metadata={_SHAPE_KEY: json.dumps(list(values.shape[1:]))}))
    return pa.Table.from_arrays(arrays, schema=pa.schema(fields))


def ground_truth_arrays(table: pa.Table, path: Path) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    for field in table.schema:
        if field.name in ("timestamp", "frame_index"):
            continue
        values = column_array(table, field.name, path)
        shape = json.loads((field.metadata or {}).get(_SHAPE_KEY, b"null"))
        if shape is not None:
            values = values.reshape(len(values), *shape)
        out[field.name] = values
    return out
