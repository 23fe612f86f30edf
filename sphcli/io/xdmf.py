"""Particle output as XDMF: particles.xdmf (XML, a temporal collection of grids) with the
arrays in particles.h5 (HDF5). Every ParaView opens it (its "XDMF Reader"), as do VisIt and
meshio.

meshio's TimeSeriesWriter is not used: it writes the geometry once and every later step
xi:includes it, so it cannot represent moving particles, nor a particle count that changes.
Here each frame is its own Uniform grid with its own geometry, one Polyvertex cell per particle
(without cells ParaView draws nothing in the default views). The numpy -> XDMF type names are
meshio's, so meshio's XDMF reader reads what is written here.

Each frame is appended to the HDF5 file, which is then closed (like the VTKHDF writer), and the
XML index is rewritten under a temporary name and moved into place, so readers never see a frame
whose data is not written yet.
"""

from __future__ import annotations

import pathlib
from xml.sax.saxutils import quoteattr

import h5py
import numpy as np

from .atomic import output_error, write_atomic
from .framelock import FrameLock
from .vtkhdf import RESERVE_BYTES, _reserve, _unraisable, check_writer_args, prepare_frame

XDMF_NAME = "particles.xdmf"
H5_NAME = "particles.h5"


def _attribute_type(a: np.ndarray) -> str:
    # Not meshio's attribute_type: it calls 6 columns "Tensor6", which VTK's reader expands to
    # 9 components, and other widths "Matrix", which VTK reads as one tuple of N*k values.
    # "Vector" with Dimensions "N k" reads back as k components in VTK and in meshio.
    return "Scalar" if a.ndim == 1 else "Vector"


def _data_item(a: np.ndarray, h5path: str) -> str:
    # Imported here: meshio costs 0.1-0.4 s to import, and sphcli.io is imported by every
    # command (the case schema lists the formats).
    from meshio.xdmf.common import numpy_to_xdmf_dtype

    number_type, precision = numpy_to_xdmf_dtype[a.dtype.name]
    dims = " ".join(str(s) for s in a.shape)
    return (f'<DataItem Dimensions="{dims}" NumberType="{number_type}" Precision="{precision}" '
            f'Format="HDF">{H5_NAME}:{h5path}</DataItem>')


class XDMFWriter:
    """Write run_dir/particles.xdmf + particles.h5, one grid per frame. Same interface as
    VTKHDFWriter; the particle count may change between frames."""

    def __init__(self, run_dir: pathlib.Path, dimension: int, attrs: dict[str, str],
                 compression: int = 0):
        check_writer_args(dimension, compression)
        self.dimension = dimension
        self.compression = compression
        self.run_dir = pathlib.Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.path = self.run_dir / XDMF_NAME
        self.h5_path = self.run_dir / H5_NAME
        self.attrs = {str(k): str(v) for k, v in attrs.items()}
        self._grids: list[str] = []  # one <Grid> element per finished frame
        self._connectivity: set[int] = set()  # particle counts with a /connectivity/N dataset
        self._lock = FrameLock(self.h5_path)
        with h5py.File(self.h5_path, "w", locking=False) as f:
            for key, value in self.attrs.items():
                f.attrs[key] = value
            f.attrs["dimension"] = np.int64(dimension)
            f.create_group("frames")
            f.create_group("connectivity")
        self._write_index()

    @property
    def n_frames(self) -> int:
        return len(self._grids)

    def write(self, time: float, step: int, points: np.ndarray,
              fields: dict[str, np.ndarray]) -> None:
        points, fields = prepare_frame(self.dimension, points, fields)
        n = points.shape[0]
        k = len(self._grids)
        group = f"/frames/{k:06d}"
        kw = {}
        if self.compression > 0:
            kw = dict(compression="gzip", compression_opts=self.compression, shuffle=True)
        need = RESERVE_BYTES + (5 * (points.nbytes + sum(a.nbytes for a in fields.values())
                                     + 8 * n)) // 4
        try:
            _reserve(self.h5_path, need)  # a full disk fails here, before HDF5 writes
            with _unraisable() as ignored:
                self._write_h5(group, time, step, points, fields, n, kw)
                if ignored:
                    raise ignored[0]
        except (OSError, RuntimeError) as e:
            raise output_error(e.with_traceback(None), self.h5_path,
                               f"frame {k} not written") from None
        cells = np.empty((n, 1), dtype="<i8")  # only its shape and type go into the XML
        lines = [
            f'<Grid Name="frame_{k:06d}" GridType="Uniform">',
            f'<Time Value="{float(time)!r}"/>',
            f'<Information Name="Step" Value="{int(step)}"/>',
            f'<Topology TopologyType="Polyvertex" NumberOfElements="{n}" NodesPerElement="1">',
            _data_item(cells, f"/connectivity/{n}"),
            "</Topology>",
            '<Geometry GeometryType="XYZ">',
            _data_item(points, f"{group}/points"),
            "</Geometry>",
        ]
        for name, a in fields.items():
            lines += [f'<Attribute Name={quoteattr(name)} AttributeType="{_attribute_type(a)}" '
                      f'Center="Node">', _data_item(a, f"{group}/{name}"), "</Attribute>"]
        lines.append("</Grid>")
        self._grids.append("\n".join(lines))
        self._write_index()

    def _write_h5(self, group, time, step, points, fields, n, kw) -> None:
        with self._lock.writing(), h5py.File(self.h5_path, "a", locking=False) as f:
            if group in f:  # left by a write that failed part-way
                del f[group]
            g = f.create_group(group)
            g.attrs["time"] = float(time)
            g.attrs["step"] = int(step)
            # Kept open and flushed: h5py drops the errors of a dataset's destructor.
            written = [g.create_dataset("points", data=points, **kw)]
            for name, a in fields.items():
                written.append(g.create_dataset(name, data=a, **kw))
            # One vertex cell per particle; one dataset per distinct particle count.
            if n not in self._connectivity:
                written.append(f.create_dataset(f"/connectivity/{n}",
                                                data=np.arange(n, dtype="<i8")[:, None]))
            for ds in written:
                ds.flush()
            written.clear()
            f.flush()
        self._connectivity.add(n)

    def _write_index(self) -> None:
        info = "".join(f"<Information Name={quoteattr(k)} Value={quoteattr(v)}/>\n"
                       for k, v in self.attrs.items())
        text = (
            '<?xml version="1.0"?>\n'
            '<Xdmf Version="3.0">\n<Domain>\n' + info
            # Only grids inside the collection: meshio counts its children as time steps.
            + '<Grid Name="particles" GridType="Collection" CollectionType="Temporal">\n'
            + "".join(g + "\n" for g in self._grids)
            + "</Grid>\n</Domain>\n</Xdmf>\n"
        )
        write_atomic(self.path, text, fsync=False)

    def close(self) -> None:
        """Nothing to do: both files are complete once write() returns."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
