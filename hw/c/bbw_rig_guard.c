/*
 * bbw_rig_guard.c -- the rig's MotorCommand rules R1-R7 (see bbw_rig_guard.h, hw/c/README.md).
 *
 * A line-by-line port of bbw_sim/rig/guard.py (CommandGuard) and
 * bbw_sim/rig/protocol/validator.py (FrameValidator); comments name the Python
 * they mirror.  Bit positions, scaling and DBC ranges come from the cantools codec.
 */
#include "bbw_rig_guard.h"

#include <math.h> /* INFINITY, isfinite (macros only: no libm needed) */

/* Indices into g->rx[], in the order of bbw_rig_guard_init(). */
enum { RX_MOTOR_COMMAND = 0, RX_SIM_FAULT = 1, RX_VISUAL_CUE = 2 };

/* ------------------------------------------------------------------ checksum and counter */
static uint8_t crc8_update(uint8_t crc, const uint8_t *data, size_t len)
{
    size_t i;
    int b;
    for (i = 0; i < len; i++) {
        crc ^= data[i];
        for (b = 0; b < 8; b++)
            crc = (crc & 0x80u) ? (uint8_t)((crc << 1) ^ BBW_CRC8_POLY) : (uint8_t)(crc << 1);
    }
    return crc;
}

uint8_t bbw_crc8_sae_j1850(const uint8_t *data, size_t len)
{
    return (uint8_t)(crc8_update(BBW_CRC8_INIT, data, len) ^ BBW_CRC8_XOR_OUT);
}

uint8_t bbw_crc8_frame(uint32_t id, const uint8_t data[8])
{
    uint8_t idb[2];
    uint8_t crc;
    idb[0] = (uint8_t)(id & 0xFFu);
    idb[1] = (uint8_t)((id >> 8) & 0x07u);
    crc = crc8_update(BBW_CRC8_INIT, idb, 2);
    crc = crc8_update(crc, data, BBW_CHECKSUM_BYTE);
    return (uint8_t)(crc ^ BBW_CRC8_XOR_OUT);
}

unsigned bbw_counter_step(unsigned last, unsigned counter)
{
    return (counter + BBW_COUNTER_MODULO - (last % BBW_COUNTER_MODULO)) % BBW_COUNTER_MODULO;
}

bool bbw_counter_accepts(unsigned last, unsigned counter)
{
    unsigned step = bbw_counter_step(last, counter);
    return step >= 1u && step <= BBW_MAX_COUNTER_STEP;
}

/* ------------------------------------------------------------------ setup */
bool bbw_rig_guard_receives(uint32_t id)
{
    return id == PEDAL_RIG_MOTOR_COMMAND_FRAME_ID || id == PEDAL_RIG_SIM_FAULT_FRAME_ID ||
           id == PEDAL_RIG_VISUAL_CUE_FRAME_ID;
}

static bool positive(double x) { return isfinite(x) && x > 0.0; }

int bbw_rig_guard_init(struct bbw_rig_guard *g, const struct bbw_rig_limits *limits, double dt_s)
{
    static const struct bbw_rig_limits defaults = BBW_RIG_LIMITS_DEFAULT;
    const uint32_t ids[BBW_RX_IDS] = {PEDAL_RIG_MOTOR_COMMAND_FRAME_ID, PEDAL_RIG_SIM_FAULT_FRAME_ID,
                                      PEDAL_RIG_VISUAL_CUE_FRAME_ID};
    size_t i;
    unsigned char *p = (unsigned char *)g;

    if (limits == NULL)
        limits = &defaults;
    if (!positive(limits->torque_limit_nm) || !isfinite(limits->pull_limit_nm) || limits->pull_limit_nm < 0.0 ||
        !positive(limits->max_slew_nm_per_s) || !positive(limits->watchdog_s) || !positive(dt_s))
        return -1;
    for (i = 0; i < sizeof *g; i++)
        p[i] = 0;
    g->limits = *limits;
    g->dt_s = dt_s;
    g->max_step_nm = limits->max_slew_nm_per_s * dt_s;      /* self.max_step_nm */
    g->rate_window_s = BBW_RATE_WINDOW_PERIODS * dt_s;      /* self._rate_window_s */
    for (i = 0; i < BBW_RX_IDS; i++) {
        g->rx[i].id = ids[i];
        g->rx[i].last_counter = -1;
    }
    g->counts.last_rejected_id = -1;
    g->last_t = -INFINITY;
    g->accepted_ts = -INFINITY;
    g->code = BBW_FAULT_NONE;
    return 0;
}

const struct bbw_rx_counts *bbw_rig_guard_counts(const struct bbw_rig_guard *g) { return &g->counts; }

bool bbw_rig_guard_sends(uint32_t id)
{
    return id == PEDAL_RIG_PEDAL_STATE_FRAME_ID || id == PEDAL_RIG_MOTOR_FEEDBACK_FRAME_ID ||
           id == PEDAL_RIG_RIG_FAULT_FRAME_ID || id == PEDAL_RIG_RIG_STATUS_FRAME_ID;
}

void bbw_rig_guard_set_stamp_offset(struct bbw_rig_guard *g, double offset_s)
{
    g->has_offset = true;
    g->stamp_offset_s = offset_s;
}

/* ------------------------------------------------------------------ R1: validity (FrameValidator.decode) */
/* Unpack through the codec and check every payload signal against the DBC range
 * (layout.py FrameLayout.unpack); *counter gets the rolling counter. */
static bool unpack_in_range(int idx, const uint8_t *data, struct bbw_rx_frame *f, uint8_t *counter)
{
    switch (idx) {
    case RX_MOTOR_COMMAND: {
        struct pedal_rig_motor_command_t *m = &f->u.motor_command;
        (void)pedal_rig_motor_command_unpack(m, data, BBW_FRAME_LENGTH_BYTES);
        *counter = m->counter;
        return pedal_rig_motor_command_torque_nm_is_in_range(m->torque_nm) &&
               pedal_rig_motor_command_enable_is_in_range(m->enable) &&
               pedal_rig_motor_command_pedal_counter_is_in_range(m->pedal_counter) &&
               pedal_rig_motor_command_session_is_in_range(m->session) &&
               pedal_rig_motor_command_counter_is_in_range(m->counter);
    }
    case RX_SIM_FAULT: {
        struct pedal_rig_sim_fault_t *m = &f->u.sim_fault;
        (void)pedal_rig_sim_fault_unpack(m, data, BBW_FRAME_LENGTH_BYTES);
        *counter = m->counter;
        return pedal_rig_sim_fault_code_is_in_range(m->code) && pedal_rig_sim_fault_active_is_in_range(m->active) &&
               pedal_rig_sim_fault_detail_is_in_range(m->detail) &&
               pedal_rig_sim_fault_counter_is_in_range(m->counter);
    }
    default: {
        struct pedal_rig_visual_cue_t *m = &f->u.visual_cue;
        (void)pedal_rig_visual_cue_unpack(m, data, BBW_FRAME_LENGTH_BYTES);
        *counter = m->counter;
        return pedal_rig_visual_cue_visual_angle_rad_is_in_range(m->visual_angle_rad) &&
               pedal_rig_visual_cue_speed_m_s_is_in_range(m->speed_m_s) &&
               pedal_rig_visual_cue_phase_is_in_range(m->phase) &&
               pedal_rig_visual_cue_counter_is_in_range(m->counter);
    }
    }
}

static int rx_index(uint32_t id)
{
    if (id == PEDAL_RIG_MOTOR_COMMAND_FRAME_ID)
        return RX_MOTOR_COMMAND;
    if (id == PEDAL_RIG_SIM_FAULT_FRAME_ID)
        return RX_SIM_FAULT;
    if (id == PEDAL_RIG_VISUAL_CUE_FRAME_ID)
        return RX_VISUAL_CUE;
    return -1;
}

/* Checks in order: format, length, checksum, DBC range, counter.  Only accepted frames move
 * the counter reference. */
static enum bbw_rx_result validate(struct bbw_rig_guard *g, int idx, const struct bbw_can_frame *fr,
                                   struct bbw_rx_frame *f)
{
    struct bbw_rx_counts *c = &g->counts;
    struct bbw_rx_state *rx;
    uint8_t counter = 0;
    unsigned step;

    if (idx < 0 || (fr->flags & BBW_CAN_EXTENDED)) {
        c->ignored++;
        return BBW_RX_IGNORED;
    }
    rx = &g->rx[idx];
    if (fr->flags & (BBW_CAN_REMOTE | BBW_CAN_ERROR | BBW_CAN_FD)) {
        c->bad_format++;
        return BBW_RX_BAD_FORMAT;
    }
    if (fr->len != BBW_FRAME_LENGTH_BYTES || fr->dlc != BBW_FRAME_LENGTH_BYTES) {
        c->bad_length++;
        return BBW_RX_BAD_LENGTH;
    }
    if (bbw_crc8_frame(rx->id, fr->data) != fr->data[BBW_CHECKSUM_BYTE]) {
        c->bad_checksum++;
        return BBW_RX_BAD_CHECKSUM;
    }
    f->id = rx->id;
    if (!unpack_in_range(idx, fr->data, f, &counter)) {
        c->out_of_range++;
        return BBW_RX_OUT_OF_RANGE;
    }
    if (rx->last_counter >= 0) {
        step = bbw_counter_step((unsigned)rx->last_counter, counter);
        if (step == 0u || step > BBW_MAX_COUNTER_STEP) {
            c->stale_counter++;
            return BBW_RX_STALE_COUNTER;
        }
        c->lost += step - 1u;
    }
    rx->last_counter = counter;
    c->accepted++;
    return BBW_RX_ACCEPTED;
}

/* ------------------------------------------------------------------ per frame (CommandGuard.receive) */
enum bbw_rx_result bbw_rig_guard_receive(struct bbw_rig_guard *g, const struct bbw_can_frame *frame,
                                         double now_s, struct bbw_rx_frame *out)
{
    struct bbw_rx_frame local;
    struct bbw_rx_frame *f = out != NULL ? out : &local;
    int idx = rx_index(frame->id);
    enum bbw_rx_result r;

    bool rated = frame->id == PEDAL_RIG_MOTOR_COMMAND_FRAME_ID && !(frame->flags & BBW_CAN_EXTENDED);
    bool had_reference = false;
    uint32_t lost = g->counts.lost;
    double ts = frame->timestamp_s;

    if (rated) {
        /* R2 rate: 11-bit MotorCommand frames (valid or not, any other flags) by receive timestamp. */
        if (g->rate_n > 0 && ts < g->rate_t[(g->rate_head + g->rate_n - 1u) % BBW_RATE_RING]) {
            g->rate_head = 0; /* the bus clock stepped back: restart the window from this frame */
            g->rate_n = 0;
        }
        if (g->rate_n == BBW_RATE_RING) { /* keep the newest: only they decide (see header) */
            g->rate_head = (uint8_t)((g->rate_head + 1u) % BBW_RATE_RING);
            g->rate_n--;
        }
        g->rate_t[(g->rate_head + g->rate_n) % BBW_RATE_RING] = ts;
        g->rate_n++;
        /* R1: after a gap longer than MAX_COUNTER_STEP - 0.5 periods (receive timestamps) frames may
           have been lost beyond what the counter can tell from an old frame: resynchronise */
        if (ts - g->accepted_ts > ((double)BBW_MAX_COUNTER_STEP - 0.5) * g->dt_s)
            g->rx[RX_MOTOR_COMMAND].last_counter = -1;
        had_reference = g->rx[RX_MOTOR_COMMAND].last_counter >= 0;
    }
    r = validate(g, idx, frame, f);
    if (rated) {
        if (r == BBW_RX_ACCEPTED && had_reference && g->counts.lost == lost) {
            /* R2: a disable frame (enable=0, 0 N*m) of the locked session with the counter exactly
               last + 1 is not counted (the simulator's exit burst; it can only stop the motor) */
            const struct pedal_rig_motor_command_t *m = &f->u.motor_command;
            if (m->enable == 0u && pedal_rig_motor_command_torque_nm_decode(m->torque_nm) == 0.0 && g->locked &&
                m->session == g->session)
                g->rate_n--; /* the newest stamp, this frame's */
        }
        while (g->rate_n > 0 && ts - g->rate_t[g->rate_head] > g->rate_window_s) {
            g->rate_head = (uint8_t)((g->rate_head + 1u) % BBW_RATE_RING);
            g->rate_n--;
        }
        if (g->rate_n > BBW_RATE_WINDOW_PERIODS + BBW_RATE_SLACK_FRAMES) {
            g->second = true;
            g->second_id = frame->id;
        }
    }
    if (r == BBW_RX_IGNORED && !(frame->flags & BBW_CAN_EXTENDED) && bbw_rig_guard_sends(frame->id)) {
        g->second = true; /* R2: a frame on an ID only the rig sends, and this rig did not send it */
        g->second_id = frame->id;
        return BBW_RX_FOREIGN;
    }
    if (r != BBW_RX_ACCEPTED && r != BBW_RX_IGNORED) {
        /* R3: rejections of one ID within BBW_BAD_FRAME_WINDOW_S, by now_s. */
        struct bbw_rx_state *rx = &g->rx[idx];
        g->counts.last_rejected_id = (int32_t)rx->id;
        if (rx->n_rejects > 0 && now_s < rx->reject_t[(rx->reject_head + rx->n_rejects - 1u) % BBW_REJECT_RING]) {
            rx->reject_head = 0; /* the clock stepped back: restart this ID's window */
            rx->n_rejects = 0;
        }
        if (rx->n_rejects == BBW_REJECT_RING) {
            rx->reject_head = (uint8_t)((rx->reject_head + 1u) % BBW_REJECT_RING);
            rx->n_rejects--;
        }
        rx->reject_t[(rx->reject_head + rx->n_rejects) % BBW_REJECT_RING] = now_s;
        rx->n_rejects++;
        while (rx->n_rejects > 0 && now_s - rx->reject_t[rx->reject_head] > BBW_BAD_FRAME_WINDOW_S) {
            rx->reject_head = (uint8_t)((rx->reject_head + 1u) % BBW_REJECT_RING);
            rx->n_rejects--;
        }
        if (rx->n_rejects >= BBW_BAD_FRAME_REJECTS) {
            g->bad = true;
            g->bad_id = rx->id;
        }
        if (idx == RX_MOTOR_COMMAND && r == BBW_RX_STALE_COUNTER) {
            g->second = true; /* R2: a well-formed command with a counter we have already had */
            g->second_id = rx->id;
        }
        return r;
    }
    if (r == BBW_RX_ACCEPTED && idx == RX_MOTOR_COMMAND) {
        const struct pedal_rig_motor_command_t *m = &f->u.motor_command;
        g->accepted_ts = frame->timestamp_s;
        if (!g->locked) {
            g->locked = true;
            g->session = m->session;
        } else if (m->session != g->session) {
            g->second = true; /* R2: another simulator's session */
            g->second_id = frame->id;
            return BBW_RX_OTHER_SESSION;
        }
        g->cmd.torque_nm = pedal_rig_motor_command_torque_nm_decode(m->torque_nm);
        g->cmd.enable = m->enable != 0u;
        g->cmd.pedal_counter = m->pedal_counter;
        g->cmd.session = m->session;
        g->cmd.counter = m->counter;
        g->has_cmd = true;
        /* R4: its receive time on the tick clock (never later than now_s) */
        g->last_t = !g->has_offset ? now_s
                  : (frame->timestamp_s + g->stamp_offset_s < now_s ? frame->timestamp_s + g->stamp_offset_s : now_s);
        g->tick_cmds++; /* R1b */
        if (!g->cmd.enable || g->cmd.torque_nm == 0.0) {
            g->tick_zero = true;
            g->tick_zero_counter = g->cmd.counter;
        }
        if (!g->cmd.enable)
            g->seen_disable = true;
    }
    return r;
}

/* ------------------------------------------------------------------ per tick (CommandGuard.step) */
void bbw_rig_guard_trip(struct bbw_rig_guard *g, uint8_t code, uint16_t detail)
{
    uint32_t bit = (uint32_t)1u << (code % 32u);
    g->raised = true; /* R6: no re-arm in this tick */
    if (!(g->latch_codes[code / 32u] & bit)) { /* announced once per latch */
        g->latch_codes[code / 32u] |= bit;
        if (g->n_onsets < BBW_MAX_ONSETS) {
            g->onsets[g->n_onsets].code = code;
            g->onsets[g->n_onsets].detail = detail;
            g->n_onsets++;
        }
        g->n_faults++;
    }
    /* the newest code, except that a watchdog never hides the cause of an existing latch:
       the simulator re-arms a watchdog latch by itself, any other only with the operator */
    if (!(g->latched && code == BBW_FAULT_WATCHDOG && g->code != BBW_FAULT_WATCHDOG))
        g->code = code;
    g->latched = true;
    g->seen_disable = false;
    if (code == BBW_FAULT_SECOND_SENDER && g->locked && !g->has_refused) {
        /* R6: the session locked at the latch's first second_sender: a sender with it may be the forger */
        g->has_refused = true;
        g->refused_session = g->session;
    }
}

static uint16_t saturate_u16(double x) /* int(min(0xFFFF, x)) for x >= 0 */
{
    return x >= 65535.0 ? (uint16_t)65535u : (uint16_t)x;
}

double bbw_rig_guard_step(struct bbw_rig_guard *g, double now_s, struct bbw_rig_tick *out)
{
    struct bbw_rig_tick local;
    struct bbw_rig_tick *t = out != NULL ? out : &local;
    const struct bbw_rig_limits *lim = &g->limits;
    const struct bbw_motor_command *cmd = g->has_cmd ? &g->cmd : NULL;
    double target = 0.0;
    bool fresh, zero;
    uint8_t i;

    t->n_cleared = 0;
    if (g->second)
        bbw_rig_guard_trip(g, BBW_FAULT_SECOND_SENDER, (uint16_t)g->second_id);
    if (g->bad)
        bbw_rig_guard_trip(g, BBW_FAULT_BAD_FRAME, (uint16_t)g->bad_id);
    g->second = false;
    g->bad = false;
    if (g->tick_cmds > 1u) {
        g->held = true; /* R1b: more than one command this tick: none of them is applied */
        g->held_ticks++;
    } else if (g->tick_cmds == 1u) {
        g->held = false;
    }
    zero = g->tick_zero;
    g->tick_cmds = 0;
    g->tick_zero = false;
    fresh = now_s - g->last_t <= lim->watchdog_s;
    if (!fresh && cmd != NULL && !g->watchdog) {
        g->watchdog = true;
        bbw_rig_guard_trip(g, BBW_FAULT_WATCHDOG, saturate_u16((now_s - g->last_t) * 1000));
        g->locked = false; /* R4: a new sender may lock after a silence */
        g->session = 0;
        g->rx[RX_MOTOR_COMMAND].last_counter = -1; /* resync */
    }
    if (fresh && g->watchdog)
        g->watchdog = false;
    if (g->latched && fresh && g->seen_disable && cmd != NULL && cmd->enable && !g->raised &&
        !(g->has_refused && g->locked && g->session == g->refused_session)) {
        g->latched = false; /* R6: enable=0 then enable=1, and no fault raised in this tick */
        g->has_refused = false;
        t->cleared[t->n_cleared++] = g->code;
        g->code = BBW_FAULT_NONE;
        for (i = 0; i < 8u; i++)
            g->latch_codes[i] = 0;
    }
    if (cmd != NULL && fresh && cmd->enable && !g->latched) {
        if (cmd->torque_nm > lim->torque_limit_nm || cmd->torque_nm < -lim->pull_limit_nm)
            bbw_rig_guard_trip(g, BBW_FAULT_OVER_TORQUE,
                 saturate_u16(cmd->torque_nm < 0.0 ? -cmd->torque_nm : cmd->torque_nm)); /* R5 */
        else if (g->held)
            target = zero ? 0.0 : g->torque_nm; /* R1b: hold (or off at once), never toward them */
        else
            target = cmd->torque_nm;
    }
    if (target == 0.0 || g->latched) {
        g->torque_nm = 0.0; /* R7: off at once (also for a command of exactly 0 N*m: the safe direction) */
    } else {
        double d = target - g->torque_nm;
        double s = g->max_step_nm;
        g->torque_nm += d > s ? s : (d < -s ? -s : d);
    }
    /* MotorFeedback names the command whose torque is applied: in a held tick (R1b) the one
       before (its torque is held), or the tick's disable/zero command when it drops to zero */
    if (cmd != NULL) {
        if (!g->held)
            g->applied_counter = cmd->counter;
        else if (zero)
            g->applied_counter = g->tick_zero_counter;
    }
    g->raised = false; /* the tick is over: faults raised from now on count for the next one */

    t->torque_nm = g->torque_nm;
    t->fault_code = g->code;
    t->latched = g->latched;
    t->watchdog = g->watchdog;
    t->fault_active = g->latched || g->watchdog;
    t->motor_enabled = cmd != NULL && cmd->enable && !g->latched && !g->watchdog;
    t->session = g->locked ? g->session : 0u;
    t->command_counter = g->applied_counter;
    t->n_onsets = g->n_onsets; /* the events of this tick (CommandGuard.take_events) */
    for (i = 0; i < g->n_onsets; i++)
        t->onsets[i] = g->onsets[i];
    g->n_onsets = 0;
    return g->torque_nm;
}
