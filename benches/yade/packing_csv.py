"""Reading a grainmat packing.csv (`grainmat pack`): the one reader of the YADE scripts."""


def read_packing(path):
    """Return (header dict, list of (x, y, r)) from a grainmat packing.csv."""
    with open(path) as f:
        first = f.readline().strip()
        if not first.startswith("#"):
            raise SystemExit(
                f"{path}: first line must be '# cell_x=... cell_y=... [cell_xy=... cell_yx=...] thickness=... density=...'"
            )
        hdr = {}
        for tok in first[1:].split():
            k, _, v = tok.partition("=")
            hdr[k] = float(v)
        for key in ("cell_x", "cell_y", "thickness", "density"):
            if key not in hdr:
                raise SystemExit(f"{path}: header lacks {key}")
        cols = [c.strip() for c in f.readline().strip().split(",")]
        if cols[:3] != ["x", "y", "r"]:
            raise SystemExit(f"{path}: second line must be 'x,y,r', got {cols}")
        discs = []
        for line in f:
            line = line.strip()
            if not line:
                continue
            x, y, r = (float(v) for v in line.split(",")[:3])
            discs.append((x, y, r))
    return hdr, discs
