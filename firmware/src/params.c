#include "twip/params.h"
#include "common_priv.h"

#include <math.h>
#include <string.h>

twip_status_t twip_param_check(const twip_param_desc_t *d, float value)
{
  if (d == NULL) {
    return TWIP_ERR_NULL;
  }
  if (!twip_finite(value)) {
    return TWIP_ERR_NAN;
  }
  if (value < d->min || value > d->max) {
    return TWIP_ERR_RANGE;
  }
  switch (d->type) {
  case TWIP_PARAM_F32:
    return TWIP_OK;
  case TWIP_PARAM_U8:
  case TWIP_PARAM_I8:
  case TWIP_PARAM_U16:
  case TWIP_PARAM_I16:
  case TWIP_PARAM_U32:
  case TWIP_PARAM_I32:
    return (floorf(value) == value) ? TWIP_OK : TWIP_ERR_TYPE;
  default:
    return TWIP_ERR_INVALID;
  }
}

float twip_param_get(const twip_param_desc_t *d, const void *base)
{
  if (d == NULL || base == NULL) {
    return 0.0f;
  }
  const uint8_t *p = (const uint8_t *)base + d->offset;
  switch (d->type) {
  case TWIP_PARAM_U8: { uint8_t v; memcpy(&v, p, sizeof v); return (float)v; }
  case TWIP_PARAM_I8: { int8_t v; memcpy(&v, p, sizeof v); return (float)v; }
  case TWIP_PARAM_U16: { uint16_t v; memcpy(&v, p, sizeof v); return (float)v; }
  case TWIP_PARAM_I16: { int16_t v; memcpy(&v, p, sizeof v); return (float)v; }
  case TWIP_PARAM_U32: { uint32_t v; memcpy(&v, p, sizeof v); return (float)v; }
  case TWIP_PARAM_I32: { int32_t v; memcpy(&v, p, sizeof v); return (float)v; }
  case TWIP_PARAM_F32: { float v; memcpy(&v, p, sizeof v); return v; }
  default: return 0.0f;
  }
}

twip_status_t twip_param_put(const twip_param_desc_t *d, void *base, float value)
{
  if (d == NULL || base == NULL) {
    return TWIP_ERR_NULL;
  }
  const twip_status_t st = twip_param_check(d, value);
  if (st != TWIP_OK) {
    return st;
  }
  uint8_t *p = (uint8_t *)base + d->offset;
  switch (d->type) {
  case TWIP_PARAM_U8: { const uint8_t v = (uint8_t)value; memcpy(p, &v, sizeof v); break; }
  case TWIP_PARAM_I8: { const int8_t v = (int8_t)value; memcpy(p, &v, sizeof v); break; }
  case TWIP_PARAM_U16: { const uint16_t v = (uint16_t)value; memcpy(p, &v, sizeof v); break; }
  case TWIP_PARAM_I16: { const int16_t v = (int16_t)value; memcpy(p, &v, sizeof v); break; }
  case TWIP_PARAM_U32: { const uint32_t v = (uint32_t)value; memcpy(p, &v, sizeof v); break; }
  case TWIP_PARAM_I32: { const int32_t v = (int32_t)value; memcpy(p, &v, sizeof v); break; }
  case TWIP_PARAM_F32: memcpy(p, &value, sizeof value); break;
  default: return TWIP_ERR_INVALID;
  }
  return TWIP_OK;
}

/* strncmp(a, b, TWIP_PARAM_NAME_MAX) == 0, inline: the table search is on the
 * link's per-frame path (PARAM_SET / PARAM_REQUEST_READ by name), and most
 * entries differ in the first characters, so a call per entry cost ~35 host
 * instructions each (~5,500 per lookup over the whole table; docs/target.md). */
/* MAVLink param_id comparison from char `from` on (the chars before it known
 * equal): 0 when a and b are the same name (at most TWIP_PARAM_NAME_MAX chars,
 * a NUL ends a name); otherwise the order of the first differing byte as
 * unsigned char (a NUL sorts first). Reads b only up to the first difference
 * or NUL, never past 16 bytes. */
static int name_cmp(const char *a, const char *b, uint32_t from)
{
  for (uint32_t k = from; k < TWIP_PARAM_NAME_MAX; k++) {
    const unsigned char ca = (unsigned char)a[k];
    const unsigned char cb = (unsigned char)b[k];
    if (ca != cb) {
      return (ca < cb) ? -1 : 1;
    }
    if (ca == 0u) {
      return 0;
    }
  }
  return 0;
}

int32_t twip_param_find(const twip_param_desc_t *table, uint32_t n, const char *name)
{
  if (table == NULL || name == NULL) {
    return -1;
  }
  for (uint32_t i = 0; i < n; i++) {
    if (table[i].name != NULL && name_cmp(table[i].name, name, 0u) == 0) {
      return (int32_t)i;
    }
  }
  return -1;
}

/* entry i against entry j for the sort: by name (an entry without a name sorts
 * after every named one), then by index, so equal names keep table order and
 * the first of them is the one twip_param_find returns */
static bool entry_before(const twip_param_desc_t *table, uint32_t i, uint32_t j)
{
  const char *a = table[i].name;
  const char *b = table[j].name;
  if (a == NULL || b == NULL) {
    return (a != NULL) || (b == NULL && i < j);
  }
  const int c = name_cmp(a, b, 0u);
  return (c != 0) ? (c < 0) : (i < j);
}

twip_status_t twip_param_sort(const twip_param_desc_t *table, uint32_t n, uint8_t *order,
                              uint32_t capacity, uint8_t *first)
{
  if (table == NULL || order == NULL || first == NULL) {
    return TWIP_ERR_NULL;
  }
  if (n > capacity || n > TWIP_PARAM_SORT_MAX) {
    return TWIP_ERR_RANGE;
  }
  /* insertion sort, once per twip_init: n^2/4 comparisons on average */
  for (uint32_t i = 0; i < n; i++) {
    uint32_t k = i;
    while (k > 0u && entry_before(table, i, order[k - 1u])) {
      order[k] = order[k - 1u];
      k--;
    }
    order[k] = (uint8_t)i;
  }
  /* first[j]: the rank of the first entry whose name does not start below
   * 'A' + j (unnamed entries, last, count as above every name) */
  uint32_t r = 0;
  for (uint32_t j = 0; j < TWIP_PARAM_BUCKETS; j++) {
    const unsigned char c = (unsigned char)('A' + j);
    while (r < n && table[order[r]].name != NULL && (unsigned char)table[order[r]].name[0] < c) {
      r++;
    }
    first[j] = (uint8_t)r;
  }
  return TWIP_OK;
}

int32_t twip_param_find_sorted(const twip_param_desc_t *table, uint32_t n, const uint8_t *order,
                               const uint8_t *first, const char *name)
{
  if (table == NULL || order == NULL || first == NULL || name == NULL) {
    return -1;
  }
  /* the ranks whose names start with name[0]: for 'A'..'Z' one bucket, where
   * char 0 is known equal and the comparisons start at char 1; any other
   * first byte searches everything below 'A' or from the end of 'Z' on */
  const unsigned char c0 = (unsigned char)name[0];
  uint32_t lo;
  uint32_t hi;
  uint32_t from = 0;
  if (c0 < (unsigned char)'A') {
    lo = 0;
    hi = first[0];
  } else if (c0 > (unsigned char)'Z') {
    lo = first[TWIP_PARAM_BUCKETS - 1u];
    hi = n;
  } else {
    lo = first[c0 - (unsigned char)'A'];
    hi = first[c0 - (unsigned char)'A' + 1u];
    from = 1;
  }
  if (hi > n) {
    hi = n; /* not built by twip_param_sort for this n */
  }
  /* lower bound in [lo, hi): the first rank whose name is not below `name`.
   * The last time hi moves it moves to that rank, so the comparison made
   * there says whether it is the name: no second pass over the chars. */
  int32_t found = -1;
  while (lo < hi) {
    const uint32_t mid = lo + (hi - lo) / 2u;
    const uint32_t i = order[mid];
    if (i >= n) {
      return -1; /* not an index of this table: not built by twip_param_sort */
    }
    const char *e = table[i].name;
    int c = 1;
    if (e != NULL) {
      /* char 0 is skipped only where it is c0 (always, in a bucket built by
       * twip_param_sort): whatever order / first hold, no read past an
       * entry's NUL and an answer is an entry really called `name` */
      c = name_cmp(e, name, ((unsigned char)e[0] == c0) ? from : 0u);
    }
    if (c < 0) {
      lo = mid + 1u;
    } else {
      hi = mid;
      found = (c == 0) ? (int32_t)i : -1;
    }
  }
  return found;
}
