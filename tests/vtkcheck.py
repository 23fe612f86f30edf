"""What ParaView would see: step through a particles.vtkhdf with VTK's own reader."""
from __future__ import annotations


def vtk_point_counts(path) -> list[int]:
    """The number of points VTK's vtkHDFReader reads in each step of the file."""
    from vtkmodules.vtkIOHDF import vtkHDFReader

    reader = vtkHDFReader()
    reader.SetFileName(str(path))
    reader.UpdateInformation()
    counts = []
    for k in range(reader.GetNumberOfSteps()):
        reader.SetStep(k)
        reader.Update()
        counts.append(reader.GetOutput().GetNumberOfPoints())
    return counts
