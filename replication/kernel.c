/* The learners' episode loops in C: the same iterations as the Python loops of
 * replication/agents.py (QLearningAgent._episode_pitch_only, DQNAgent.simulate), for
 * iterations of plain mj_step calls at one servo target (no command hold on simulated
 * time) and for the authors' Gazebo world's iterations (replication/gazebo.py).
 * replication/kernel.py compiles and loads this file; the tests pin the two paths
 * bit-identical.
 *
 * One call runs iterations until the episode ends or the chunk of random numbers is used
 * up (k == chunk); Python then draws the next chunk from the agent's generator, exactly
 * where the Python loop draws it, and calls again. Compiled without -ffast-math and with
 * -ffp-contract=off, so every floating-point operation is the Python loop's, in its order.
 */
#include <math.h>
#include <stdint.h>

typedef void (*mj_step_fn)(const void *m, void *d);

typedef struct {
    /* physics */
    mj_step_fn step;
    const void *m;
    void *d;
    double *ctrl;        /* mjData.ctrl: both wheel servos */
    const double *quat;  /* the root joint's quaternion (w, x, y, z) in mjData.qpos */
    int64_t nstep;       /* mj_step calls per iteration (control_period) */
    int64_t quat_y;      /* 1: reading = quat[2] * scale; 0: true pitch in degrees */
    double scale, deg, limit;
    const double *servo; /* servo target of each action (the clipped command / radius) */
    /* exploration: this chunk's uniforms and random actions */
    const double *u;
    const int64_t *ra;
    int64_t chunk, k;
    double eps, shrink;
    /* the episode */
    int64_t length, cap, last; /* last: the action whose target ctrl holds, -1 none */
    double x;                  /* the current reading */
    int64_t status;            /* 0 running, 1 left the limit, 2 reached the cap */
    double target;             /* a leaving iteration is penalised if length - 1 <= target */
    double penalty;
    /* Q-learning: table (states x actions), policy, pitch bins */
    double *q;
    int64_t *pi;
    int64_t s, n_actions, top;
    double alpha, gamma, lo, inv_w;
    /* DQN: greedy segments (action of x: acts[bisect_right(cuts, x)]) and replay memory */
    const double *cuts;
    const int64_t *acts;
    int64_t n_cuts;
    double *ms, *mr, *ms2;
    int64_t *ma;
    uint8_t *mdone;
    int64_t capacity, pos, size;
    /* the authors' Gazebo world (replication/gazebo.py, GazeboWorld), world = 1 */
    int64_t world;
    double *qvel;
    int64_t nv, velocity_reset;
    const double *command; /* the clipped command (m/s) of each action */
    double latest, radius; /* the newest command; the wheel radius */
    int64_t hold, steps, next_update, iteration, stepped;
    const int64_t *draws; /* physics steps of the coming iterations; wn < 0: nstep each */
    int64_t wk, wn;
    int64_t stale;
    double previous;
} Episode;

static double fresh_reading(const Episode *e) {
    if (e->quat_y) return e->quat[2] * e->scale;
    const double w = e->quat[0], x = e->quat[1], y = e->quat[2], z = e->quat[3];
    double s = 2.0 * (w * y - z * x);
    s = s > 1.0 ? 1.0 : (s < -1.0 ? -1.0 : s);
    return asin(s) * e->deg;
}

/* GazeboWorld.command, .iterate (its run: the plugin's update check, the velocity reset,
 * mj_step, per physics step) and .reading. */
static double world_iterate(Episode *e, int64_t a) {
    e->latest = e->command[a];
    if (!e->hold) e->ctrl[0] = e->ctrl[1] = e->latest / e->radius;
    const int64_t n = e->wn < 0 ? e->nstep : e->draws[e->wk++];
    int64_t k = e->steps, nxt = e->next_update;
    for (int64_t i = 0; i < n; i++) {
        if (e->hold && k >= nxt) {
            e->ctrl[0] = e->ctrl[1] = e->latest / e->radius;
            nxt += e->hold;
        }
        if (e->velocity_reset)
            for (int64_t j = 0; j < e->nv; j++) e->qvel[j] = 0.0;
        e->step(e->m, e->d);
        k++;
    }
    e->steps = k;
    e->next_update = nxt;
    if (n) e->stepped = 1;
    e->iteration++;
    if (e->iteration == 1 && e->stale) return e->previous;
    return fresh_reading(e);
}

/* One iteration's physics and reading; returns the reading. */
static double iterate(Episode *e, int64_t a) {
    if (e->world) return world_iterate(e, a);
    if (a != e->last) {
        e->ctrl[0] = e->ctrl[1] = e->servo[a];
        e->last = a;
    }
    for (int64_t i = 0; i < e->nstep; i++) e->step(e->m, e->d);
    return fresh_reading(e);
}

/* True while the next iteration has its random numbers: this chunk's exploration draws
 * and, in a world with drawn iteration lengths, the world's. */
static int drawn(const Episode *e) { return e->k < e->chunk && (e->wn < 0 || e->wk < e->wn); }

/* epsilon-greedy's random side: the random action, or -1 (greedy). */
static int64_t explore(Episode *e) {
    const int64_t k = e->k++;
    if (e->u[k] <= e->eps) {
        e->eps *= e->shrink;
        return e->ra[k];
    }
    return -1;
}

static int inside(const Episode *e, double x) { return -e->limit < x && x < e->limit; }

/* QLearningAgent._repair_policy on row s after Q(s, a) changed from old. */
static void repair(Episode *e, int64_t s, int64_t a, double old) {
    double *row = e->q + s * e->n_actions;
    const int64_t best = e->pi[s];
    if (a == best) {
        if (row[a] < old) {
            int64_t arg = 0;
            for (int64_t i = 1; i < e->n_actions; i++)
                if (row[i] > row[arg]) arg = i;
            if (row[best] < row[arg]) e->pi[s] = arg;
        }
    } else if (row[a] > row[best]) {
        e->pi[s] = a;
    }
}

static int64_t pitch_bin(const Episode *e, double x) {
    const double v = (x - e->lo) * e->inv_w;
    if (v < 0.0) return 0; /* int() truncates toward zero: (-1, 0) is bin 0 as well */
    if (v >= (double)e->top) return e->top;
    return (int64_t)v;
}

/* Tabular Q-learning, the paper's pitch bins and Watkins' rule. Returns status. */
int64_t q_episode(Episode *e) {
    while (e->status == 0 && drawn(e)) {
        const int64_t length = ++e->length;
        int64_t a = explore(e);
        const int64_t s = e->s;
        if (a < 0) a = e->pi[s];
        const double x = iterate(e, a);
        e->x = x;
        double *row = e->q + s * e->n_actions;
        const double old = row[a];
        if (!inside(e, x)) {
            e->status = 1;
            if ((double)(length - 1) <= e->target) {
                row[a] = old + e->alpha * (e->penalty - old);
                repair(e, s, a, old);
            }
            break;
        }
        const int64_t s2 = pitch_bin(e, x);
        const double next = e->q[s2 * e->n_actions + e->pi[s2]];
        const double new_ = old + e->alpha * (1.0 + e->gamma * next - old);
        row[a] = new_;
        const int64_t best = e->pi[s];
        if (a == best) {
            if (new_ < old) repair(e, s, a, old);
        } else if (new_ > row[best]) {
            e->pi[s] = a;
        }
        e->s = s2;
        if (length >= e->cap) e->status = 2;
    }
    return e->status;
}

static void remember(Episode *e, double s, int64_t a, double r, double s2, uint8_t done) {
    const int64_t p = e->pos;
    e->ms[p] = s;
    e->ma[p] = a;
    e->mr[p] = r;
    e->ms2[p] = s2;
    e->mdone[p] = done;
    e->pos = (p + 1) % e->capacity;
    if (e->size < e->capacity) e->size++;
}

static int64_t greedy(const Episode *e, double x) {
    int64_t lo = 0, hi = e->n_cuts; /* bisect_right */
    while (lo < hi) {
        const int64_t mid = (lo + hi) / 2;
        if (x < e->cuts[mid]) hi = mid;
        else lo = mid + 1;
    }
    return e->acts[lo];
}

/* DQN's episode without updates: epsilon-greedy on the greedy segments, into the replay
 * memory. Returns status. */
int64_t dqn_episode(Episode *e) {
    while (e->status == 0 && drawn(e)) {
        const int64_t length = ++e->length;
        int64_t a = explore(e);
        const double x = e->x;
        if (a < 0) a = greedy(e, x);
        const double x2 = iterate(e, a);
        if (!inside(e, x2)) {
            e->status = 1;
            if ((double)(length - 1) <= e->target) remember(e, x, a, e->penalty, x2, 1);
            e->x = x2;
            break;
        }
        remember(e, x, a, 1.0, x2, 0);
        e->x = x2;
        if (length >= e->cap) e->status = 2;
    }
    return e->status;
}
