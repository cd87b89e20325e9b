"""Regenerate docs/gallery.md and its images: one command, every figure with the command that drew it.

Usage::

    python docs/make_gallery.py [--work DIR] [--docs docs]

Runs the granpde commands below (a run whose file exists in the work folder
is reused, so an interrupted regeneration continues), draws every figure with
``granpde plot``, and writes ``docs/gallery.md`` quoting each command next to
its image, with the text the analysis commands printed.  The full plug-train
run (60 s of flow, 256 points) is the expensive step.
"""

from __future__ import annotations

import argparse
import shlex
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


class Gallery:
    def __init__(self, work: Path, docs: Path):
        self.work, self.docs = work, docs
        self.images = docs / "gallery"
        self.sections: list[str] = []
        work.mkdir(parents=True, exist_ok=True)
        self.images.mkdir(parents=True, exist_ok=True)

    def show(self, arg) -> str:
        """An argument as the page quotes it: the work folder as ``gallery_work``, images under ``docs/gallery``."""
        text = str(arg)
        for folder, name in ((self.images, "docs/gallery"), (self.work, "gallery_work")):
            text = text.replace(str(folder), name)
        return text

    def granpde(self, *args, reuse: Path | None = None) -> tuple[str, str]:
        """Run ``granpde ARGS`` (skipped if ``reuse`` exists); returns (command as quoted, its stdout)."""
        shown = "granpde " + " ".join(shlex.quote(self.show(a)) for a in args)
        if reuse is not None and reuse.exists():
            print(f"reusing {reuse} ({shown})", flush=True)
            return shown, ""
        print(f"$ {shown}", flush=True)
        start = time.perf_counter()
        r = subprocess.run([sys.executable, "-m", "granpde", *map(str, args)], capture_output=True, text=True)
        if r.returncode not in (0, 1):  # 1: verify above its tolerance, a run stopped early: still drawn
            raise SystemExit(f"gallery: `{shown}` failed ({r.returncode}):\n{r.stderr}")
        print(f"  ({time.perf_counter() - start:.0f} s)", flush=True)
        return shown, r.stdout

    def figure(self, title: str, image: str, text: str, commands: list[str], output: str = ""):
        block = [f"## {title}", "", f"![{title}](gallery/{image})", "", text, "", "```", *commands, "```"]
        if output.strip():
            block += ["", "printed:", "", "```", output.rstrip(), "```"]
        self.sections.append("\n".join(block))

    def write(self):
        head = [
            "# Gallery",
            "",
            "What granpde draws, each image with the commands that made it. Regenerate all of it with",
            "",
            "    python docs/make_gallery.py --work gallery_work",
            "",
            "(the run files go to the work folder; images to `docs/gallery/`). Every figure here is",
            "`granpde plot` of a file written by a granpde command; `granpde plot --help` lists the options.",
        ]
        (self.docs / "gallery.md").write_text("\n".join(head) + "\n\n" + "\n\n".join(self.sections) + "\n")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--work", default="gallery_work", help="folder for the run files (default gallery_work)")
    p.add_argument("--docs", default=str(ROOT / "docs"), help="docs folder (gallery.md and gallery/ images)")
    args = p.parse_args(argv)
    g = Gallery(Path(args.work), Path(args.docs))
    W, I = g.work, g.images

    # 1. the paper's Fig. 3, corrected: both wall-stress signs, continuous theory
    pub, res = W / "published.nc", W / "resistive.nc"
    grid = ["--kD", "0:5:1001", "--kD", "0:0.2:401", "--rows", "0"]
    c1, _ = g.granpde("dispersion", "paper_fig3", *grid, "-o", pub, reuse=pub)
    c2, _ = g.granpde("dispersion", "paper_fig3", "--set", "closure.wall_stress_sign=resistive", *grid, "-o", res, reuse=res)
    c3, _ = g.granpde("plot", pub, res, "-o", I / "dispersion.png")
    _, table = g.granpde("dispersion", "paper_fig3", "--rows", "0")
    g.figure("Fig. 3 of the paper, corrected", "dispersion.png",
             "Growth rate ω_i t_d of both branches against kD for the paper's printed (anti-damping) wall-stress "
             "sign and for the resisting one; crosses: the real roots of the paper's printed quartic.",
             [c1, c2, c3, "granpde dispersion paper_fig3 --rows 0"], table)

    # 2. the verification fits
    rep = W / "verify.nc"
    c1, out = g.granpde("verify", "growth_check", "--modes", "1-3", "--set", "domain.points=140",
                        "--set", "domain.length_over_D=70", "-o", rep, reuse=rep)
    c2, _ = g.granpde("plot", rep, "-o", I / "verification.png")
    g.figure("Measured growth rates and their fits", "verification.png",
             "Small-amplitude runs of the full model: measured ω (symbols) on the semi-discrete and continuous "
             "theory, relative errors against the tolerance, and the evidence: ln|a_b(t)| of every mode with the "
             "fitted line over its window.", [c1, c2], out.splitlines()[-1] if out else "")

    # 3. the paper model: a signed perturbation on a diverging map
    run = W / "default.nc"
    c1, _ = g.granpde("run", "default", "-q", "-o", run, reuse=run)
    c2, _ = g.granpde("plot", run, "--scale", "per-time", "-o", I / "default_spacetime.png")
    g.figure("The paper model: pressure perturbation", "default_spacetime.png",
             "The default scene (the paper's parameters, resistive wall stress): p = P/P_0 - 1 on a diverging map "
             "centred on zero, each profile divided by its largest |p| (`--scale per-time`), so the decaying "
             "waves stay visible; amplitude history beside it.", [c1, c2])

    # 4. the plug train: growth, saturation, co-moving frame, spectrum, movie
    plug = W / "plug_train.nc"
    c0, _ = g.granpde("run", "plug_train", "-q", "-o", plug, reuse=plug)
    c1, _ = g.granpde("plot", plug, "--t", "0:25", "-o", I / "plug_growth.png")
    g.figure("A growing plug train", "plug_growth.png",
             "The plug-train closure from 0.1 % noise: the compactness c over (z/D, t) in the first 25 s, the rms "
             "and half-range beside it, profiles below; dots: the plugs detected where the pattern exceeds 1 % of c_0.",
             [c0, c1])
    c2, _ = g.granpde("plot", plug, "--t", "40:60", "--frame", "comoving", "-o", I / "plug_saturated_comoving.png")
    _, plugs = g.granpde("plugs", plug)
    g.figure("The saturated train, co-moving", "plug_saturated_comoving.png",
             "The last 20 s in the frame moving with the measured celerity: the plugs stand still, their shape "
             "and spacing can be read; profiles below.", [c0, c2, f"granpde plugs {g.show(plug)}"], plugs)
    c3, _ = g.granpde("plot", plug, "--spectrum", "-o", I / "plug_spectrum.png")
    _, growth = g.granpde("growth", plug)
    g.figure("Spectrum: growth and saturation of each mode", "plug_spectrum.png",
             "Left: amplitude of the strongest Fourier modes against t (straight lines on the log axis: linear "
             "growth; plateaus: saturation). Right: the k-omega power with the lines omega = v_0 k and omega = c k "
             "(measured celerity).", [c0, c3, f"granpde growth {g.show(plug)}"], growth)
    gif = W / "plug_train.gif"
    c4, out = g.granpde("plot", plug, "--t", "40:60", "--movie", gif)
    from PIL import Image

    with Image.open(gif) as movie:
        movie.seek(movie.n_frames - 1)
        movie.convert("RGB").save(I / "plug_movie_frame.png")
    g.figure("A movie frame", "plug_movie_frame.png",
             f"The last frame of the animated profiles (`--movie OUT.gif` with Pillow; OUT.mp4 with ffmpeg when "
             f"it is installed); the command printed: {g.show(out.strip())}", [c0, c4, "# frame: the GIF's last frame, saved as PNG with Pillow"])

    # 5. speed against error: redrawn from the benchmark's stored measurements (the runs take ~30 min)
    stored = ROOT / "benchmarks" / "results" / "work_precision.json"
    if stored.exists():
        copy = W / "work_precision.json"
        copy.write_text(stored.read_text())
        cmd = [sys.executable, str(ROOT / "benchmarks" / "work_precision.py"), "--plot-only", str(copy)]
        subprocess.run(cmd, check=True, capture_output=True)
        image = W / "work_precision_plug_train_saturated.png"
        (I / image.name).write_bytes(image.read_bytes())
        g.figure("Work-precision: the saturated plug train", image.name,
                 "Wall time against error for every solver on the saturated plug train, redrawn from the "
                 "measurements stored in benchmarks/results/work_precision.json (docs/benchmarks.md: how they "
                 "were taken, on which machine and load).",
                 ["python benchmarks/work_precision.py --json --out benchmarks/results   # the measurements (~30 min)",
                  f"python benchmarks/work_precision.py --plot-only {g.show(copy)}"])
    g.write()
    print(f"wrote {g.docs / 'gallery.md'} and {len(g.sections)} images in {I}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
