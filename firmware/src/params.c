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
