@ The EABI's double addition, subtraction and multiplication for the Cortex-M4F (no
@ double-precision FPU): the `softfloat` crate's fast paths (firmware/softfloat, the host-tested
@ specification) in Thumb-2 assembly, and compiler-builtins' general routines for zeros,
@ subnormals, infinities, NaNs and results outside the normal range (the original arguments,
@ tail-called). Arguments and results in r0:r1 (low, high word) and r2:r3, as the EABI's base
@ procedure call standard has them. See firmware/src/float.rs.
    .syntax unified
    .thumb

@ Saves the arguments (for the general routine) and r4-r8, lr; r4, r5 = the exponent fields
@ of a and b; on to `general` unless both are normal (1 to 2046).
.macro normal_operands general
    push    {r0-r8, lr}
    ubfx    r4, r1, #20, #11
    ubfx    r5, r3, #20, #11
    movw    r12, #2046
    subs    r6, r4, #1
    cmp     r6, r12
    bhs     \general
    subs    r6, r5, #1
    cmp     r6, r12
    bhs     \general
.endm

@ The product r0:r8:r7:r5 shifted right by `shift` (53 when its bit 105 is set, else 52): the
@ mantissa in r1 (low word) and r3 (high word), the round bit (the one below) in r2, the
@ bits below that (nonzero: sticky) in r7, and the exponent field r4 = ea + eb − 1075 + shift.
.macro product_top shift
    lsr     r1, r7, #(\shift - 32)
    orr     r1, r1, r8, lsl #(64 - \shift)
    lsr     r3, r8, #(\shift - 32)
    orr     r3, r3, r0, lsl #(64 - \shift)
    ubfx    r2, r7, #(\shift - 33), #1
    bfc     r7, #(\shift - 33), #(65 - \shift)
    orr     r7, r7, r5
    subw    r4, r4, #(1075 - \shift)
.endm

@ On to `general` when the high word `hi` of a rounded result has the infinity's exponent
@ (r12 and lr scratch: lr is saved and restored from the stack either way).
.macro finite_or hi, general
    ubfx    r12, \hi, #20, #11
    movw    lr, #2047
    cmp     r12, lr
    beq     \general
.endm

@ a + b. Registers: r0:r1 a (after ordering |a| >= |b|), r2:r3 b, r4 a's exponent, r5 the
@ exponent gap, r6 the sign, r7 the word shifted out of b (the remainder below the last place),
@ lr bit 31: the signs differ.
    .section .text.__aeabi_dadd,"ax",%progbits
    .global __aeabi_dadd
    .type __aeabi_dadd,%function
    .thumb_func
__aeabi_dadd:
    normal_operands .Ladd_general
    bic     r6, r1, #0x80000000
    bic     r7, r3, #0x80000000
    subs    r8, r0, r2
    sbcs    r8, r6, r7
    bhs     .Ladd_ordered
    mov     r6, r0
    mov     r0, r2
    mov     r2, r6
    mov     r6, r1
    mov     r1, r3
    mov     r3, r6
    mov     r6, r4
    mov     r4, r5
    mov     r5, r6
.Ladd_ordered:
    subs    r5, r4, r5
    cmp     r5, #60
    bhi     .Ladd_return_a
    eor     lr, r1, r3
    and     r6, r1, #0x80000000
    ubfx    r1, r1, #0, #20
    orr     r1, r1, #0x100000
    ubfx    r3, r3, #0, #20
    orr     r3, r3, #0x100000
    movs    r7, #0
    cmp     r5, #0
    beq     .Ladd_aligned
    cmp     r5, #32
    beq     .Ladd_gap32
    bhi     .Ladd_gap_wide
    rsb     r8, r5, #32
    lsl     r7, r2, r8
    lsr     r2, r2, r5
    lsl     r8, r3, r8
    orr     r2, r2, r8
    lsr     r3, r3, r5
    b       .Ladd_aligned
.Ladd_gap32:
    mov     r7, r2
    mov     r2, r3
    movs    r3, #0
    b       .Ladd_aligned
.Ladd_gap_wide:
    sub     r8, r5, #32
    rsb     r12, r8, #32
    lsl     r7, r2, r12
    cmp     r7, #0
    lsr     r7, r2, r8
    lsl     r12, r3, r12
    orr     r7, r7, r12
    it      ne
    orrne   r7, r7, #1
    lsr     r2, r3, r8
    movs    r3, #0
.Ladd_aligned:
    tst     lr, #0x80000000
    bne     .Ladd_subtract
    adds    r0, r0, r2
    adc     r1, r1, r3
    tst     r1, #0x200000
    beq     .Ladd_round
    and     r8, r7, #1
    orr     r7, r8, r7, lsr #1
    orr     r7, r7, r0, lsl #31
    lsrs    r1, r1, #1
    rrx     r0, r0
    add     r4, r4, #1
    movw    r12, #2046
    cmp     r4, r12
    bhi     .Ladd_general
    b       .Ladd_round
.Ladd_subtract:
    rsbs    r7, r7, #0
    sbcs    r0, r0, r2
    sbc     r1, r1, r3
    tst     r1, #0x100000
    bne     .Ladd_round
    cmp     r5, #2
    blo     .Ladd_cancel
    adds    r7, r7, r7
    adcs    r0, r0, r0
    adc     r1, r1, r1
    subs    r4, r4, #1
    beq     .Ladd_general
    b       .Ladd_round
.Ladd_cancel:
    lsr     r7, r7, #31
    adds    r0, r0, r0
    adc     r1, r1, r1
    orr     r0, r0, r7
    orrs    r8, r0, r1
    beq     .Ladd_zero
    cmp     r1, #0
    beq     .Ladd_cancel_low
    clz     r8, r1
    b       .Ladd_cancel_shift
.Ladd_cancel_low:
    clz     r8, r0
    add     r8, r8, #32
.Ladd_cancel_shift:
    sub     r8, r8, #10
    subs    r4, r4, r8
    ble     .Ladd_general
    subs    r8, r8, #1
    beq     .Ladd_cancel_done
    cmp     r8, #32
    bhs     .Ladd_cancel_far
    rsb     r12, r8, #32
    lsl     r1, r1, r8
    lsr     r12, r0, r12
    orr     r1, r1, r12
    lsl     r0, r0, r8
    b       .Ladd_cancel_done
.Ladd_cancel_far:
    sub     r8, r8, #32
    lsl     r1, r0, r8
    movs    r0, #0
.Ladd_cancel_done:
    movs    r7, #0
.Ladd_round:
    sub     r4, r4, #1
    add     r1, r1, r4, lsl #20
    cmp     r7, #0x80000000
    blo     .Ladd_rounded
    bne     .Ladd_up
    tst     r0, #1
    beq     .Ladd_rounded
.Ladd_up:
    adds    r0, r0, #1
    adc     r1, r1, #0
.Ladd_rounded:
    finite_or r1, .Ladd_general
    orr     r1, r1, r6
.Ladd_return_a:
    add     sp, sp, #16
    pop     {r4-r8, pc}
.Ladd_zero:
    movs    r0, #0
    movs    r1, #0
    add     sp, sp, #16
    pop     {r4-r8, pc}
.Ladd_general:
    pop     {r0-r8, lr}
    b.w     __adddf3
    .size __aeabi_dadd, . - __aeabi_dadd

@ a − b = a + (−b) (compiler-builtins' subtraction is the same).
    .section .text.__aeabi_dsub,"ax",%progbits
    .global __aeabi_dsub
    .type __aeabi_dsub,%function
    .thumb_func
__aeabi_dsub:
    eor     r3, r3, #0x80000000
    b.w     __aeabi_dadd
    .size __aeabi_dsub, . - __aeabi_dsub

@ a · b. The 106-bit product of the mantissas in r0:r8:r7:r5 (UMULL and three UMAAL), then
@ its top 53 bits (r1 low, r3 high), the round bit (r2) and the sticky bits (r7), the
@ exponent (r4), the sign (r6).
    .section .text.__aeabi_dmul,"ax",%progbits
    .global __aeabi_dmul
    .type __aeabi_dmul,%function
    .thumb_func
__aeabi_dmul:
    normal_operands .Lmul_general
    eor     r6, r1, r3
    and     r6, r6, #0x80000000
    add     r4, r4, r5
    ubfx    r1, r1, #0, #20
    orr     r1, r1, #0x100000
    ubfx    r3, r3, #0, #20
    orr     r3, r3, #0x100000
    umull   r5, r7, r0, r2
    movs    r8, #0
    umaal   r7, r8, r0, r3
    movs    r0, #0
    umaal   r7, r0, r1, r2
    umaal   r8, r0, r1, r3
    tst     r0, #0x200
    beq     .Lmul_low
    product_top 53
    b       .Lmul_round
.Lmul_low:
    product_top 52
.Lmul_round:
    cmp     r4, #1
    blt     .Lmul_general
    cmp     r4, r12
    bgt     .Lmul_general
    sub     r4, r4, #1
    add     r3, r3, r4, lsl #20
    cmp     r2, #0
    beq     .Lmul_rounded
    and     r2, r1, #1
    orrs    r7, r7, r2
    beq     .Lmul_rounded
    adds    r1, r1, #1
    adc     r3, r3, #0
.Lmul_rounded:
    finite_or r3, .Lmul_general
    mov     r0, r1
    orr     r1, r3, r6
    add     sp, sp, #16
    pop     {r4-r8, pc}
.Lmul_general:
    pop     {r0-r8, lr}
    b.w     __muldf3
    .size __aeabi_dmul, . - __aeabi_dmul
