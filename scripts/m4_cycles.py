#!/usr/bin/env python3
"""Cycle estimate of the Cortex-M4F bench image from its executed instruction stream.

QEMU counts instructions (``-icount``), not cycles. This script runs the bench image
``havis-qemu-bench`` in its trace mode (semihosting argument ``trace``: a short run of each
controller plus the network's parts, every timed part bracketed by the marker functions
``trace_mark_in_<part>`` / ``trace_mark_out``), has QEMU log every executed instruction
(``-singlestep -d exec,nochain``: one translation block per instruction, every execution
logged, so the log is the exact dynamic PC stream), disassembles the image with
``llvm-objdump`` and weights each executed instruction with the Cortex-M4 timings below.

Timing table (Cortex-M4 Technical Reference Manual r0p1, "Processor instructions" and "FPU
instruction set" tables; cycles per instruction when nothing stalls):

  integer ALU, shifts, compares, MOV, IT, MUL/MLA/MLS, SMULL/UMULL/SMLAL/UMLAL,
  SMLAD/SMLAW and the other DSP multiplies, SSAT/USAT, extend, bitfield   1
  SDIV/UDIV                                                  2-12, counted as 12 (bound)
  LDR/STR single (any size), VLDR/VSTR                       2, or 1 when it follows another
                                                             load/store single (the two
                                                             pipeline their address and data
                                                             phases), except a load whose base
                                                             register the previous load wrote
  LDRD/STRD                                                  1 + 2
  LDM/STM/PUSH/POP, VLDM/VSTM/VPUSH/VPOP                     1 + N (N words moved)
  branch taken, BL, BX, POP/LDM/LDR into PC                  + P = 2 pipeline refill (the TRM
                                                             gives 1 to 3 by alignment and
                                                             width of the target)
  branch not taken                                           1
  VADD/VSUB/VMUL/VNMUL/VABS/VNEG/VCMP(E)/VCVT/VMOV/VMRS/VMSR 1 (VMOV of two core registers 2)
  VMLA/VMLS/VNMLA/VNMLS (chained) and VFMA/VFMS/VFNMA/VFNMS  3
  VDIV, VSQRT                                                14
  FP result consumed by the next instruction                 + 1 (TRM note: arithmetic
                                                             results take one cycle longer if
                                                             the following instruction uses
                                                             them, except as the addend of a
                                                             multiply-accumulate, which is
                                                             read a cycle late)

Assumptions (a model, not a measurement):
- zero wait states: data in SRAM, code in flash behind the STM32F4's ART accelerator with
  every fetch a hit (the hot loops are far smaller than its 1 KiB instruction cache), literal
  pool loads hit too;
- no interrupts, no bus contention, no write-buffer stalls;
- an instruction skipped by IT costs what it would cost executed (QEMU logs it executed);
- no FPU hazards other than the next-instruction rule above (the M4 FPU issues in order and
  its load/store and arithmetic do not overlap beyond what the table says).

Output: per traced part, instructions and estimated cycles per visit, cycles per instruction,
and where the cycles go (class table, top functions).

Run from the repository root: ``python3 scripts/m4_cycles.py`` (builds the image first; needs
``qemu-system-arm`` and ``llvm-objdump``). ``--elf`` / ``--no-build`` use an existing image.
"""

import argparse
import collections
import os
import re
import subprocess
import sys
import tempfile
import threading

REFILL = 2  # P: pipeline refill after a taken branch (TRM: 1..3)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# Where cargo puts the image: $CARGO_TARGET_DIR if set, else the workspace's target/.
DEFAULT_ELF = os.path.join(os.environ.get("CARGO_TARGET_DIR") or os.path.join(ROOT, "target"), "thumbv7em-none-eabihf",
                           "release", "havis-qemu-bench")

CONDS = ("eq", "ne", "cs", "hs", "cc", "lo", "mi", "pl", "vs", "vc", "hi", "ls", "ge", "lt", "gt", "le", "al")

FP_1 = {"vadd", "vsub", "vmul", "vnmul", "vabs", "vneg", "vcvt", "vcvtr", "vcvtb", "vcvtt"}
FP_MAC = {"vmla", "vmls", "vnmla", "vnmls", "vfma", "vfms", "vfnma", "vfnms"}
FP_LONG = {"vdiv", "vsqrt"}
INT_MUL = {
    "mul", "muls", "mla", "mls", "smull", "umull", "smlal", "umlal", "smmul", "smmla", "smmls", "smmulr",
    "smlad", "smladx", "smlsd", "smlsdx", "smuad", "smuadx", "smusd", "smusdx", "smlabb", "smlabt",
    "smlatb", "smlatt", "smlawb", "smlawt", "smulbb", "smulbt", "smultb", "smultt", "smulwb", "smulwt",
    "smlald", "smlaldx", "smlsld", "umaal", "smlalbb", "smlalbt", "smlaltb", "smlaltt",
}
DIV = {"sdiv", "udiv"}
LOAD1 = {"ldr", "ldrb", "ldrh", "ldrsb", "ldrsh", "ldrex", "ldrt", "ldrbt", "ldrht"}
STORE1 = {"str", "strb", "strh", "strex", "strt"}
LDST2 = {"ldrd", "strd"}
LDM = {"ldm", "ldmia", "ldmdb", "ldmfd", "ldmea", "pop"}
STM = {"stm", "stmia", "stmdb", "stmfd", "stmea", "push"}
VLDST1 = {"vldr", "vstr"}
VLDSTM = {"vldm", "vldmia", "vldmdb", "vstm", "vstmia", "vstmdb", "vpush", "vpop"}
BRANCH = {"b", "bl", "blx", "bx", "cbz", "cbnz", "tbb", "tbh"}

S_REG = re.compile(r"\bs(\d+)\b")
D_REG = re.compile(r"\bd(\d+)\b")
R_REG = re.compile(r"\b(r\d+|sb|sl|fp|ip|sp|lr|pc)\b")


def base_mnemonic(m):
    """Mnemonic without width/type suffixes and condition code."""
    m = m.lower().split(".")[0]
    if m in BRANCH or m in FP_1 or m in FP_MAC or m in FP_LONG or m in INT_MUL or m in DIV:
        return m
    for table in (LOAD1, STORE1, LDST2, LDM, STM, VLDST1, VLDSTM):
        if m in table:
            return m
    if len(m) > 2 and m[-2:] in CONDS:
        stem = m[:-2]
        if stem in BRANCH or stem in LOAD1 or stem in STORE1 or stem in LDM or stem in STM or stem in VLDST1:
            return stem
        return stem
    return m


def fp_regs(ops):
    """Single-precision registers named in an operand string (d<n> counts as s<2n>, s<2n+1>)."""
    regs = set(int(x) for x in S_REG.findall(ops))
    for d in D_REG.findall(ops):
        regs.add(2 * int(d))
        regs.add(2 * int(d) + 1)
    return regs


def reg_list_words(ops):
    """Words moved by a register list {..} (ranges such as {s0-s7} or {d8-d15} expanded)."""
    m = re.search(r"\{([^}]*)\}", ops)
    if not m:
        return 1
    n = 0
    for part in m.group(1).split(","):
        part = part.strip()
        if "-" in part:
            a, b = part.split("-")
            ka = a.strip()[0]  # register kind (s or d); both ends of a range share it
            ia, ib = int(a.strip()[1:]), int(b.strip()[1:])
            words = 2 if ka == "d" else 1
            n += (ib - ia + 1) * words
        elif part.startswith("d"):
            n += 2
        elif part:
            n += 1
    return max(n, 1)


class Insn:
    __slots__ = (
        "addr", "size", "text", "cls", "base", "ls1", "dst_int", "base_reg", "branchy", "pc_extra",
        "fp_dst", "fp_src", "mac_addend", "fp_arith", "func",  # fp_src: registers read early
    )


def classify(addr, size, mnem, ops, func):
    i = Insn()
    i.addr, i.size, i.text, i.func = addr, size, (mnem + " " + ops).strip(), func
    b = base_mnemonic(mnem)
    i.ls1 = False
    i.dst_int = None
    i.base_reg = None
    i.branchy = False
    i.pc_extra = 0
    i.fp_dst = None
    i.fp_src = frozenset()
    i.mac_addend = None
    i.fp_arith = False
    ops_l = ops.lower()
    regs_fp = fp_regs(ops_l) if b.startswith("v") else set()
    if b in FP_1 or b in FP_MAC or b in FP_LONG:
        # Operands: Sd, Sn, Sm (VCVT with #fbits: Sd, Sd).
        parts = [p.strip() for p in ops_l.split(",")]
        dst = fp_regs(parts[0]) if parts else set()
        src = set()
        for p in parts[1:]:
            src |= fp_regs(p)
        i.fp_dst = min(dst) if len(dst) == 1 else None
        if b in FP_MAC:
            i.cls, i.base = "fp mac (3)", 3
            i.mac_addend = i.fp_dst  # the accumulator is read a cycle late: not in fp_src
        elif b in FP_LONG:
            i.cls, i.base = "fp div/sqrt (14)", 14
        else:
            i.cls, i.base = "fp arith (1)", 1
        i.fp_src = frozenset(src)
        i.fp_arith = True
    elif b in VLDST1:
        i.cls, i.base, i.ls1 = "fp load/store", 2, True
        m = R_REG.search(ops_l.split("[", 1)[-1])
        i.base_reg = m.group(1) if m else None
        if b == "vstr":
            i.fp_src = frozenset(fp_regs(ops_l.split(",")[0]))
    elif b in VLDSTM:
        i.cls, i.base = "fp load/store multiple", 1 + reg_list_words(ops_l)
        if b.startswith("vst") or b == "vpush":
            i.fp_src = frozenset(regs_fp)
    elif b.startswith("v"):
        # vmov, vmrs, vmsr, vcmp, vcmpe, vstm handled above; everything else 1 cycle.
        if b == "vmov":
            gpr = R_REG.findall(ops_l)
            i.base = 2 if len(gpr) >= 2 else 1
            parts = [p.strip() for p in ops_l.split(",")]
            src = set()
            for p in parts[1:]:
                src |= fp_regs(p)
            i.fp_src = frozenset(src)
            d = fp_regs(parts[0]) if parts else set()
            i.fp_dst = min(d) if len(d) == 1 else None
        else:
            i.base = 1
            i.fp_src = frozenset(regs_fp)
        i.cls = "fp move/compare"
    elif b in LOAD1 or b in STORE1:
        i.cls, i.base, i.ls1 = "load/store", 2, True
        parts = ops_l.split(",", 1)
        if b in LOAD1:
            i.dst_int = parts[0].strip()
            if i.dst_int == "pc":
                i.branchy, i.pc_extra = True, REFILL
        m = R_REG.search(ops_l.split("[", 1)[-1])
        i.base_reg = m.group(1) if m else None
    elif b in LDST2:
        i.cls, i.base = "load/store", 3
    elif b in LDM or b in STM:
        n = reg_list_words(ops_l) if "{" in ops_l else 1
        i.cls, i.base = "load/store multiple", 1 + n
        if b in LDM and re.search(r"\bpc\b", ops_l.split("{", 1)[-1]):
            i.branchy, i.pc_extra = True, REFILL
    elif b in BRANCH:
        i.cls, i.base = "branch", 1
        i.branchy, i.pc_extra = True, REFILL
        if b in ("bl", "blx"):
            i.cls = "call"
    elif b in INT_MUL:
        i.cls, i.base = "int multiply/DSP", 1
    elif b in DIV:
        i.cls, i.base = "int divide (12)", 12
    else:
        i.cls, i.base = "int alu", 1
        parts = [p.strip() for p in ops_l.split(",")]
        if parts and parts[0] == "pc" and b in ("mov", "add"):
            i.branchy, i.pc_extra = True, REFILL
    return i


def disassemble(elf):
    out = subprocess.run(
        ["llvm-objdump", "-d", "-C", "--no-show-raw-insn", elf], check=True, capture_output=True, text=True
    ).stdout
    func_re = re.compile(r"^([0-9a-f]+) <(.*)>:$")
    ins_re = re.compile(r"^\s*([0-9a-f]+):\s+(\S+)\s*(.*)$")
    rows = []
    func = "?"
    funcs = {}
    for line in out.splitlines():
        m = func_re.match(line)
        if m:
            if not m.group(2).startswith("$"):  # mapping symbols ($t, $d) are not functions
                func = m.group(2)
                funcs[int(m.group(1), 16)] = func
            continue
        m = ins_re.match(line)
        if m:
            ops = m.group(3).split("@")[0].split(";")[0].strip()
            rows.append((int(m.group(1), 16), m.group(2), ops, func))
    insns = {}
    for k, (addr, mnem, ops, fn) in enumerate(rows):
        nxt = rows[k + 1][0] if k + 1 < len(rows) else addr + 2
        size = nxt - addr if 0 < nxt - addr <= 4 else 2
        insns[addr] = classify(addr, size, mnem, ops, fn)
    return insns, funcs


def short_name(f):
    f = re.sub(r"::h[0-9a-f]{16}", "", f)
    f = re.sub(r" \(\.llvm\.\d+\)", "", f)
    f = f.replace("$LT$", "<").replace("$GT$", ">").replace("$C$", ",").replace("$u20$", " ")
    f = f.replace("..", "::")
    return f if len(f) < 70 else "..." + f[-67:]


class Region:
    def __init__(self, name):
        self.name = name
        self.visits = 0
        self.insns = 0
        self.cycles = 0
        self.cls_cycles = collections.Counter()
        self.cls_insns = collections.Counter()
        self.func_cycles = collections.Counter()


def run_trace(elf, insns, funcs):
    markers_in = {}
    marker_out = set()
    marker_ranges = []
    starts = sorted(funcs)
    for k, a in enumerate(starts):
        name = funcs[a]
        m = re.search(r"trace_mark_(in_([a-z0-9_x]+)|out)::", name)
        if not m:
            continue
        end = starts[k + 1] if k + 1 < len(starts) else a + 64
        marker_ranges.append((a, end))
        if m.group(1) == "out":
            marker_out.add(a)
        else:
            markers_in[a] = m.group(2)
    if not markers_in or not marker_out:
        sys.exit("no trace_mark_* functions in the image: is it the bench image with the trace mode?")
    in_marker = set()
    for a, e in marker_ranges:
        in_marker.update(range(a, e))

    tmp = tempfile.mkdtemp(prefix="m4cycles-")
    fifo = os.path.join(tmp, "exec.log")
    os.mkfifo(fifo)
    cmd = [
        "qemu-system-arm", "-machine", "mps2-an386", "-cpu", "cortex-m4", "-nographic",
        "-semihosting-config", "enable=on,target=native,arg=havis-qemu-bench,arg=trace",
        "-icount", "shift=5", "-singlestep", "-d", "exec,nochain", "-D", fifo, "-kernel", elf,
    ]
    qemu = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    console = []
    t = threading.Thread(target=lambda: console.extend(qemu.stderr.read().splitlines()))
    t.start()

    regions = {}
    cur = None
    prev = None  # previous counted instruction (for load/store pipelining)
    pend = None  # instruction waiting for the next PC (branch outcome, FP dependency)
    pend_region = None
    unknown = 0

    def settle(i, reg, next_pc, nxt):
        c = i.base
        if i.ls1 and reg[1] is not None and reg[1].ls1:
            p = reg[1]
            if not (p.dst_int is not None and i.base_reg is not None and p.dst_int == i.base_reg):
                c -= 1
        extra = 0
        if i.branchy and next_pc != i.addr + i.size:
            extra = i.pc_extra
        stall = 0
        # fp_src holds the registers read early (a multiply-accumulate's addend is not in it).
        if i.fp_arith and i.fp_dst is not None and nxt is not None and i.fp_dst in nxt.fp_src:
            stall = 1
        r = reg[0]
        r.insns += 1
        r.cycles += c + extra + stall
        r.cls_cycles[i.cls] += c
        r.cls_insns[i.cls] += 1
        if extra:
            r.cls_cycles["branch refill"] += extra
        if stall:
            r.cls_cycles["fp result stall"] += stall
        r.func_cycles[i.func] += c + extra + stall

    with open(fifo) as log:
        for line in log:
            try:
                pc = int(line.split("/", 2)[1], 16)
            except (IndexError, ValueError):
                continue
            i = insns.get(pc)
            if pend is not None:
                settle(pend, pend_region, pc, i)
                pend = None
            if pc in markers_in:
                name = markers_in[pc]
                cur = regions.setdefault(name, Region(name))
                cur.visits += 1
                prev = None
                continue
            if pc in marker_out:
                cur = None
                continue
            if cur is None or pc in in_marker:
                prev = None
                continue
            if i is None:
                unknown += 1
                continue
            pend, pend_region = i, (cur, prev)
            prev = i
    if pend is not None:
        settle(pend, pend_region, -1, None)
    qemu.wait()
    t.join()
    os.unlink(fifo)
    os.rmdir(tmp)
    if qemu.returncode != 0:
        sys.exit("qemu exited with %d: %s" % (qemu.returncode, "\n".join(console[-5:])))
    return regions, unknown


ORDER = [
    "hybrid_70x16", "linear_70x16", "forward_70x16", "tanh16", "update_70x16", "update_full_70x16",
    "update_biases_70x16", "update_clamped_70x16", "leak_70x16",
    "hybrid_140x32", "linear_140x32", "forward_140x32", "tanh32", "update_140x32", "leak_140x32",
]


def report(regions, unknown, detail):
    print("Cortex-M4 cycle estimate (TRM timings, zero wait states; see scripts/m4_cycles.py)")
    print("%-16s %7s %12s %12s %6s" % ("part", "visits", "instr/visit", "cycles/visit", "CPI"))
    names = [n for n in ORDER if n in regions] + sorted(set(regions) - set(ORDER))
    for n in names:
        r = regions[n]
        v = max(r.visits, 1)
        print("%-16s %7d %12.0f %12.0f %6.2f" % (n, r.visits, r.insns / v, r.cycles / v, r.cycles / max(r.insns, 1)))
    if unknown:
        print("(%d executed instructions outside the disassembly were not counted)" % unknown)
    for n in names:
        if n not in detail:
            continue
        r = regions[n]
        v = max(r.visits, 1)
        print("\n%s: cycles per visit by class (instructions per visit)" % n)
        for cls, c in r.cls_cycles.most_common():
            print("  %-24s %8.0f  (%.0f)" % (cls, c / v, r.cls_insns.get(cls, 0) / v))
        print("  top functions (cycles per visit):")
        for f, c in r.func_cycles.most_common(6):
            print("    %8.0f  %s" % (c / v, short_name(f)))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--elf", default=DEFAULT_ELF)
    ap.add_argument("--no-build", action="store_true")
    ap.add_argument("--detail", default="hybrid_70x16,forward_70x16,update_70x16,tanh16,hybrid_140x32",
                    help="comma-separated parts to break down ('' for none)")
    a = ap.parse_args()
    if not a.no_build:
        subprocess.run(["cargo", "build", "--release", "--bin", "havis-qemu-bench"], cwd=os.path.join(ROOT, "firmware"),
                       check=True)
    insns, funcs = disassemble(a.elf)
    regions, unknown = run_trace(a.elf, insns, funcs)
    report(regions, unknown, set(x for x in a.detail.split(",") if x))


if __name__ == "__main__":
    main()
