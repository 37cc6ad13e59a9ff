/*
 * A stand-in for comedilib, for testing the `comedi` backend without a card.
 *
 * It exports the comedilib functions the backend loads, with comedilib's
 * signatures, and simulates a Sensoray 626 as the comedi s626 driver presents
 * it: subdevice 0 analog inputs (16 channels), 1 analog outputs (4 channels),
 * both 14-bit (maxdata 0x3fff) over one range of -10..+10 V; subdevice 5 the
 * encoder counters (3 channels), 24-bit (maxdata 0xffffff), wrapping.
 *
 * The test drives it through the extra `standin_*` functions: set the raw
 * counter and the analog-input codes, read back the last analog-output codes,
 * and make a call fail (-1 with comedi_errno set) after a number of calls.
 * Compiled by tests/comedi_backend.rs with the system C compiler.
 */
#include <math.h>
#include <stddef.h>
#include <string.h>

typedef unsigned int lsampl_t;

typedef struct {
    double min;
    double max;
    unsigned int unit;
} comedi_range;

/* comedilib's opaque device handle */
typedef struct {
    int open;
} comedi_t;

enum { AI_SUBDEV = 0, AO_SUBDEV = 1, COUNTER_SUBDEV = 5 };
enum { N_AI = 16, N_AO = 4, N_COUNTER = 3 };
#define ANALOG_MAXDATA 0x3fffu
#define COUNTER_MAXDATA 0xffffffu
#define UNIT_VOLT 0
#define UNIT_NONE 2

/* comedilib's errno values used here */
#define EBADSUBDEV 4 /* invalid subdevice / channel / range */
#define EIO_FAIL 5   /* the injected failure */

static comedi_t device;
static comedi_range analog_range = {-10.0, 10.0, UNIT_VOLT};
static comedi_range counter_range = {0.0, (double)COUNTER_MAXDATA, UNIT_NONE};
static lsampl_t counters[N_COUNTER];
static lsampl_t ai_codes[N_AI];
static lsampl_t ao_codes[N_AO];
static unsigned int ao_writes[N_AO];
static int last_errno;
static char device_name[256];

/* failure injection: `fail_function` fails once `fail_after` more calls succeeded */
static char fail_function[64];
static long fail_after = -1;

static int should_fail(const char *fn) {
    if (fail_after < 0 || strcmp(fn, fail_function) != 0) {
        return 0;
    }
    if (fail_after == 0) {
        last_errno = EIO_FAIL;
        return 1; /* keeps failing until standin_fail is called again */
    }
    fail_after--;
    return 0;
}

static int valid(unsigned int subdev, unsigned int chan) {
    switch (subdev) {
    case AI_SUBDEV: return chan < N_AI;
    case AO_SUBDEV: return chan < N_AO;
    case COUNTER_SUBDEV: return chan < N_COUNTER;
    default: return 0;
    }
}

/* ---- comedilib API (the subset the backend uses) ---- */

comedi_t *comedi_open(const char *filename) {
    if (should_fail("comedi_open") || filename == NULL) {
        return NULL;
    }
    strncpy(device_name, filename, sizeof device_name - 1);
    device.open = 1;
    return &device;
}

int comedi_close(comedi_t *it) {
    if (it != &device || !device.open) {
        return -1;
    }
    device.open = 0;
    return 0;
}

int comedi_data_read(comedi_t *it, unsigned int subdev, unsigned int chan, unsigned int range,
                     unsigned int aref, lsampl_t *data) {
    (void)aref;
    if (it != &device || !device.open || !valid(subdev, chan) || range != 0 || data == NULL) {
        last_errno = EBADSUBDEV;
        return -1;
    }
    if (should_fail("comedi_data_read")) {
        return -1;
    }
    *data = subdev == COUNTER_SUBDEV ? counters[chan] : subdev == AI_SUBDEV ? ai_codes[chan] : ao_codes[chan];
    return 1;
}

int comedi_data_write(comedi_t *it, unsigned int subdev, unsigned int chan, unsigned int range,
                      unsigned int aref, lsampl_t data) {
    (void)aref;
    if (it != &device || !device.open || subdev != AO_SUBDEV || chan >= N_AO || range != 0) {
        last_errno = EBADSUBDEV;
        return -1;
    }
    if (should_fail("comedi_data_write")) {
        return -1;
    }
    ao_codes[chan] = data > ANALOG_MAXDATA ? ANALOG_MAXDATA : data;
    ao_writes[chan]++;
    return 1;
}

lsampl_t comedi_get_maxdata(comedi_t *it, unsigned int subdev, unsigned int chan) {
    if (it != &device || !valid(subdev, chan)) {
        last_errno = EBADSUBDEV;
        return 0;
    }
    return subdev == COUNTER_SUBDEV ? COUNTER_MAXDATA : ANALOG_MAXDATA;
}

comedi_range *comedi_get_range(comedi_t *it, unsigned int subdev, unsigned int chan, unsigned int range) {
    if (it != &device || !valid(subdev, chan) || range != 0) {
        last_errno = EBADSUBDEV;
        return NULL;
    }
    return subdev == COUNTER_SUBDEV ? &counter_range : &analog_range;
}

/* comedilib's default out-of-range behaviour (COMEDI_OOR_NAN): the rails read as NaN */
double comedi_to_phys(lsampl_t data, const comedi_range *rng, lsampl_t maxdata) {
    if (rng == NULL || maxdata == 0 || data == 0 || data >= maxdata) {
        return NAN;
    }
    return rng->min + (rng->max - rng->min) * (double)data / (double)maxdata;
}

lsampl_t comedi_from_phys(double data, const comedi_range *rng, lsampl_t maxdata) {
    if (rng == NULL || isnan(data)) {
        return 0;
    }
    double s = (data - rng->min) / (rng->max - rng->min) * (double)maxdata;
    if (s <= 0.0) {
        return 0;
    }
    if (s >= (double)maxdata) {
        return maxdata;
    }
    return (lsampl_t)floor(s + 0.5);
}

int comedi_errno(void) {
    return last_errno;
}

const char *comedi_strerror(int errnum) {
    switch (errnum) {
    case 0: return "No error";
    case EBADSUBDEV: return "Invalid subdevice, channel or range (stand-in)";
    case EIO_FAIL: return "Input/output error (stand-in: injected failure)";
    default: return "Unknown error (stand-in)";
    }
}

/* ---- test controls ---- */

void standin_set_counter(unsigned int chan, unsigned int raw) {
    if (chan < N_COUNTER) {
        counters[chan] = raw & COUNTER_MAXDATA;
    }
}

void standin_set_ai(unsigned int chan, unsigned int code) {
    if (chan < N_AI) {
        ai_codes[chan] = code > ANALOG_MAXDATA ? ANALOG_MAXDATA : code;
    }
}

unsigned int standin_ao(unsigned int chan) {
    return chan < N_AO ? ao_codes[chan] : 0;
}

unsigned int standin_ao_writes(unsigned int chan) {
    return chan < N_AO ? ao_writes[chan] : 0;
}

/* `fn` ("comedi_data_read", "comedi_data_write", "comedi_open") returns -1 (NULL)
   after `after` more successful calls; after < 0 clears the failure. */
void standin_fail(const char *fn, long after) {
    strncpy(fail_function, fn ? fn : "", sizeof fail_function - 1);
    fail_after = after;
    last_errno = 0;
}

int standin_is_open(void) {
    return device.open;
}

const char *standin_device(void) {
    return device_name;
}
