"""Compression ratios of atc files: for every filtered (deflated) dataset, its declared bytes
(values x value size) over the bytes the file stores for it (H5Dget_storage_size).

usage: /usr/bin/python3 bench/compression_ratios.py FILE.h5 ...

Prints one line per dataset and, per dataset class (/runs, /figures/values, /sweep/draws,
trajectories and channels), the largest ratio seen. The readers hold each class to a bound
(src/io/hdf5_support.h, kMaxTableCompression and kMaxTrajectoryCompression), chosen from these.
"""
import sys

import h5py


def classify(name):
    if name == "runs":
        return "/runs"
    if name.startswith("figures/"):
        return "/figures/values"
    if name.startswith("sweep/"):
        return "/sweep/draws"
    if name.startswith("trajectories/") or name.startswith("channels/"):
        return "trajectories"
    return "other"


def main():
    worst = {}
    for path in sys.argv[1:]:
        with h5py.File(path, "r") as f:
            def visit(name, obj):
                if not isinstance(obj, h5py.Dataset) or obj.compression is None:
                    return
                declared = obj.size * obj.dtype.itemsize
                stored = obj.id.get_storage_size()
                ratio = declared / stored if stored else float("inf")
                c = classify(name)
                print("%-60s %-28s %10d %10d %8.2f" % (path[-60:], name, declared, stored, ratio))
                if ratio > worst.get(c, (0, ""))[0]:
                    worst[c] = (ratio, path + ":" + name)
            f.visititems(visit)
    print("largest ratio per class:")
    for c, (ratio, where) in sorted(worst.items()):
        print("  %-16s %8.2f  %s" % (c, ratio, where))


if __name__ == "__main__":
    main()
