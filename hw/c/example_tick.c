/*
 * example_tick.c -- how a rig's 1 ms tick calls the guard (make -C hw/c run).
 *
 * Plays both sides in one process: a "simulator" packs MotorCommands with the codec,
 * the "rig" receives them, steps the guard once per tick and packs MotorFeedback and
 * RigFault frames.  A real firmware replaces make_command() by its CAN driver and
 * send() by its transmit call.
 */
#include <stdio.h>

#include "bbw_rig_guard.h"

/* Fill counter and checksum of a packed frame: the codec packs the signals, we add the
 * rolling counter (through the codec's pack) and the CRC over ID + bytes 0..6. */
static void seal(uint32_t id, uint8_t data[8]) { data[BBW_CHECKSUM_BYTE] = bbw_crc8_frame(id, data); }

static struct bbw_can_frame make_command(double torque_nm, int enable, uint16_t session, uint8_t counter, double t)
{
    struct pedal_rig_motor_command_t m;
    struct bbw_can_frame f = {0};
    pedal_rig_motor_command_init(&m);
    m.torque_nm = pedal_rig_motor_command_torque_nm_encode(torque_nm);
    m.enable = (uint8_t)enable;
    m.session = session;
    m.counter = (uint8_t)(counter % BBW_COUNTER_MODULO);
    f.id = PEDAL_RIG_MOTOR_COMMAND_FRAME_ID;
    f.dlc = f.len = PEDAL_RIG_MOTOR_COMMAND_LENGTH;
    pedal_rig_motor_command_pack(f.data, &m, sizeof f.data);
    seal(f.id, f.data);
    f.timestamp_s = t;
    return f;
}

static void send_feedback(const struct bbw_rig_tick *t, uint8_t counter)
{
    struct pedal_rig_motor_feedback_t fb;
    uint8_t data[8];
    pedal_rig_motor_feedback_init(&fb);
    fb.torque_applied_nm = pedal_rig_motor_feedback_torque_applied_nm_encode(t->torque_nm);
    fb.command_counter = t->command_counter;
    fb.session = t->session;
    fb.counter = counter;
    pedal_rig_motor_feedback_pack(data, &fb, sizeof data);
    seal(PEDAL_RIG_MOTOR_FEEDBACK_FRAME_ID, data); /* ... then send it */
}

int main(void)
{
    static const uint8_t check[] = "123456789";
    struct bbw_rig_guard g;
    struct bbw_rig_tick t;
    uint8_t tx = 0, fb_counter = 0;
    double dt = BBW_DEFAULT_DT_S;
    int k, i;

    printf("crc8(\"123456789\") = 0x%02X (expected 0x%02X)\n", bbw_crc8_sae_j1850(check, 9), BBW_CRC8_CHECK_VALUE);
    if (bbw_rig_guard_init(&g, NULL, dt) != 0)
        return 1;
    bbw_rig_guard_set_stamp_offset(&g, 0.0); /* frames are stamped with the tick timer: R4 from receive time */
    for (k = 1; k <= 40; k++) {
        double now = k * dt;
        /* the simulator: 10 ticks of 50 N*m, 10 ms silence, then enable=0 x2 and enable=1 again */
        int silent = k > 10 && k <= 20;
        int enable = !(k == 21 || k == 22);
        if (!silent) {
            struct bbw_can_frame f = make_command(50.0, enable, 4242, tx++, now - 0.0003);
            bbw_rig_guard_receive(&g, &f, now, NULL); /* 1. every frame received this tick */
        }
        bbw_rig_guard_step(&g, now, &t);              /* 2. once per tick */
        send_feedback(&t, fb_counter++ % BBW_COUNTER_MODULO); /* 3. PedalState (not shown), MotorFeedback, */
        for (i = 0; i < t.n_onsets; i++)              /*    RigFault at onsets and clears */
            printf("  t=%2d ms RigFault code %u active 1 detail %u\n", k, t.onsets[i].code, t.onsets[i].detail);
        for (i = 0; i < t.n_cleared; i++)
            printf("  t=%2d ms RigFault code %u active 0\n", k, t.cleared[i]);
        if (k % 5 == 0 || t.n_onsets || t.n_cleared)
            printf("t=%2d ms torque %6.2f N*m  fault %u latched %d session %u\n", k, t.torque_nm, t.fault_code,
                   t.latched, t.session);
    }
    return 0;
}
