"""Processor-in-the-loop (issue 12): the C core as a bare-metal Cortex-M4 image in QEMU
(firmware/port/cortex-m4), run on vectors recorded from the in-process fixed-point loop and the
cffi block tests; every output compared bit for bit with the x86 build, and the cost per step."""
