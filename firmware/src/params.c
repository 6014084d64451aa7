#include "twip/params.h"

#include <math.h>
#include <string.h>

twip_status_t twip_param_check(const twip_param_desc_t *d, float value)
{
  if (d == NULL) {
    return TWIP_ERR_NULL;
  }
  if (!twip_isfinite(value)) {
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
static bool name_eq(const char *a, const char *b)
{
  for (uint32_t k = 0; k < TWIP_PARAM_NAME_MAX; k++) {
    if (a[k] != b[k]) {
      return false;
    }
    if (a[k] == '\0') {
      return true;
    }
  }
  return true;
}

int32_t twip_param_find(const twip_param_desc_t *table, uint32_t n, const char *name)
{
  if (table == NULL || name == NULL) {
    return -1;
  }
  for (uint32_t i = 0; i < n; i++) {
    if (table[i].name != NULL && name_eq(table[i].name, name)) {
      return (int32_t)i;
    }
  }
  return -1;
}

/* Three-way version of name_eq: 0 exactly when name_eq(a, b); otherwise the
 * order of the first differing byte as unsigned char (a NUL ends a name and
 * sorts first), over at most TWIP_PARAM_NAME_MAX chars. Like name_eq it reads
 * b only up to the first difference or NUL, never past 16 bytes. */
static int name_cmp(const char *a, const char *b)
{
  for (uint32_t k = 0; k < TWIP_PARAM_NAME_MAX; k++) {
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
  const int c = name_cmp(a, b);
  return (c != 0) ? (c < 0) : (i < j);
}

twip_status_t twip_param_sort(const twip_param_desc_t *table, uint32_t n, uint8_t *order,
                              uint32_t capacity)
{
  if (table == NULL || order == NULL) {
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
  return TWIP_OK;
}

int32_t twip_param_find_sorted(const twip_param_desc_t *table, uint32_t n, const uint8_t *order,
                               const char *name)
{
  if (table == NULL || order == NULL || name == NULL) {
    return -1;
  }
  /* lower bound: the first rank whose name is not below `name` (unnamed
   * entries, at the end, count as above every name). The last time hi moves
   * it moves to that rank, so the comparison made there says whether it is
   * the name: no second pass over the chars. Every answer is an entry whose
   * whole name compared equal, whatever order holds. */
  uint32_t lo = 0;
  uint32_t hi = n;
  int32_t found = -1;
  while (lo < hi) {
    const uint32_t mid = lo + (hi - lo) / 2u;
    const uint32_t i = order[mid];
    if (i >= n) {
      return -1; /* not an index of this table: not built by twip_param_sort */
    }
    const char *e = table[i].name;
    const int c = (e != NULL) ? name_cmp(e, name) : 1;
    if (c < 0) {
      lo = mid + 1u;
    } else {
      hi = mid;
      found = (c == 0) ? (int32_t)i : -1;
    }
  }
  return found;
}
