"""The peer of `cltex envmap convert CROSS.png OUT.png --to latlong --size H`: OpenCV reads
the 4x3 cube cross (py360convert's "dice" layout is cltex's "hcross": -X +Z +X -Z across,
+Y above and -Y below +Z), py360convert.c2e resamples it bilinearly to an H x 2H
lat-long (the same size cltex writes), OpenCV writes the PNG. Works on the stored 8-bit
values (no sRGB decode), as such a script would.

    python bench/peers/py360_convert.py CROSS.png OUT.png H
"""
import sys

import cv2
import py360convert

src, dst, h = sys.argv[1], sys.argv[2], int(sys.argv[3])
cross = cv2.imread(src, cv2.IMREAD_COLOR)
pano = py360convert.c2e(cross, h, 2 * h, mode="bilinear", cube_format="dice")
if not cv2.imwrite(dst, pano):
    sys.exit(f"could not write {dst}")
