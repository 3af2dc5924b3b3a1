"""Reading an .rrd back in tests: rows per entity, and one entity's scalars (Rerun's chunk reader)."""

import numpy as np


def rrd_rows(path) -> dict[str, int]:
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        from rerun.chunk import RrdReader
    rows: dict[str, int] = {}
    for c in RrdReader(str(path)).store().stream().to_chunks():
        if not c.is_static:
            rows[c.entity_path] = rows.get(c.entity_path, 0) + c.num_rows
        else:
            rows.setdefault(c.entity_path, 0)
    return rows


def rrd_values(path, entity) -> np.ndarray:
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        from rerun.chunk import RrdReader
    out = []
    for c in RrdReader(str(path)).store().stream().to_chunks():
        if c.entity_path == entity and not c.is_static:
            rb = c.to_record_batch()
            out.append(np.array([v[0] for v in rb.column("Scalars:scalars").to_pylist()]))
    return np.concatenate(out)
