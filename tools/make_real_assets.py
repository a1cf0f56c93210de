"""Copy the real data sets this project ships from ../shared/data into assets/real/.

ds1 raw views are downsampled by 2 (INTER_AREA: 1280x1024 -> 640x512, ridge period ~8-9 px);
SIRE device prints and FVC2002 DB2_B prints are re-encoded losslessly as PNG at their own size.
Run: .venv/bin/python tools/make_real_assets.py [SHARED_DATA_DIR]
"""
import shutil
import sys
from pathlib import Path

import cv2

src = Path(sys.argv[1] if len(sys.argv) > 1 else "../shared/data")
dst = Path("assets/real")
for p in sorted((src / "ds1/raw").glob("*/*.png")):
    img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
    small = cv2.resize(img, (img.shape[1] // 2, img.shape[0] // 2), interpolation=cv2.INTER_AREA)
    out = dst / "ds1/raw" / p.name
    out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out), small, [cv2.IMWRITE_PNG_COMPRESSION, 9])
for p in sorted((src / "ds1/sire").glob("*/*.bmp")):
    out = dst / "ds1/sire" / (p.stem + ".png")
    out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out), cv2.imread(str(p), cv2.IMREAD_GRAYSCALE), [cv2.IMWRITE_PNG_COMPRESSION, 9])
for p in sorted((src / "fvc2002_db2b").glob("*.tif")):
    out = dst / "fvc2002_db2b" / (p.stem + ".png")
    out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out), cv2.imread(str(p), cv2.IMREAD_GRAYSCALE), [cv2.IMWRITE_PNG_COMPRESSION, 9])
shutil.copy(src / "README.md", dst / "SOURCE_README.md")
