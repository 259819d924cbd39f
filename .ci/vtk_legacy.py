"""Reader of the legacy ASCII VTK files orphan-remesh writes (`partition --vtk`, `flatten --vtk`):
points, cells (the point indices of each cell) and integer/double cell scalars. Shared by the
.ci scripts."""
import numpy as np


def read(path):
    """(points (N,3) float, cells: list of index lists, data: {name: float array per cell})."""
    lines = open(path).read().split("\n")
    i, pts, cells, data = 0, None, None, {}
    while i < len(lines):
        s = lines[i].strip()
        if s.startswith("POINTS"):
            n = int(s.split()[1])
            pts = np.array([list(map(float, lines[i + 1 + k].split())) for k in range(n)])
            i += n + 1
            continue
        if s.startswith("CELLS"):
            n = int(s.split()[1])
            cells = [list(map(int, lines[i + 1 + k].split()))[1:] for k in range(n)]
            i += n + 1
            continue
        if s.startswith("SCALARS"):
            name = s.split()[1]
            data[name] = np.array([float(lines[i + 2 + k]) for k in range(len(cells))])
            i += len(cells) + 2
            continue
        i += 1
    return pts, cells, data
