/**
 * @file params.h
 * @brief Typed parameter descriptors: name, type, range, unit, where the value
 *        lives in a configuration struct. The firmware's table of every tunable
 *        is in twip.c; this module is the generic machinery that validates,
 *        reads and writes one entry.
 *
 * Values cross the API as float32 (as MAVLink's PARAM_VALUE/PARAM_SET carry
 * them, C-cast encoding). Integer parameters must be integral and are stored
 * in their own type. A refused write changes nothing.
 */
#ifndef TWIP_PARAMS_H
#define TWIP_PARAMS_H

#include "twip/common.h"

/** Longest parameter name (MAVLink's param_id is 16 chars, not NUL-terminated when full). */
#define TWIP_PARAM_NAME_MAX 16

/** Parameter types; the values are MAVLink's MAV_PARAM_TYPE numbers. */
typedef enum {
  TWIP_PARAM_U8 = 1,
  TWIP_PARAM_I8 = 2,
  TWIP_PARAM_U16 = 3,
  TWIP_PARAM_I16 = 4,
  TWIP_PARAM_U32 = 5,
  TWIP_PARAM_I32 = 6,
  TWIP_PARAM_F32 = 9
} twip_param_type_t;

/** One entry of a parameter table. */
typedef struct {
  const char *name;  /**< upper-case, at most TWIP_PARAM_NAME_MAX chars */
  uint8_t type;      /**< twip_param_type_t */
  uint16_t offset;   /**< byte offset of the value in the configuration struct */
  uint16_t groups;   /**< bit mask of the modules that must be re-initialised */
  float min;         /**< smallest allowed value (inclusive) */
  float max;         /**< largest allowed value (inclusive) */
  const char *unit;  /**< SI unit, "" when dimensionless */
  const char *desc;  /**< one-line description; "" in a TWIP_PARAM_DOCS=OFF build */
} twip_param_desc_t;

/** Check a value against a descriptor (NaN, range, integrality). */
twip_status_t twip_param_check(const twip_param_desc_t *d, float value);

/** Read the value of d from the struct at base, as float. */
float twip_param_get(const twip_param_desc_t *d, const void *base);

/** Validate then store value into the struct at base; on refusal nothing is written. */
twip_status_t twip_param_put(const twip_param_desc_t *d, void *base, float value);

/**
 * Index of the entry called name (compared over at most TWIP_PARAM_NAME_MAX
 * chars, so a 16-char MAVLink id without NUL works), or -1.
 */
int32_t twip_param_find(const twip_param_desc_t *table, uint32_t n, const char *name);

/** Most entries twip_param_sort orders (its permutation is uint8_t). */
#define TWIP_PARAM_SORT_MAX 255

/** Entries of twip_param_sort's bucket array: rank boundaries of the first
 *  chars 'A'..'Z' (parameter names are upper-case). */
#define TWIP_PARAM_BUCKETS 27

/**
 * Fill order[0..n) with the permutation of table's indices that sorts the
 * entries by name: bytes compared as unsigned char over at most
 * TWIP_PARAM_NAME_MAX chars (the twip_param_find comparison), equal names in
 * table order, entries without a name last (insertion sort: init time).
 * first[0..TWIP_PARAM_BUCKETS) gets the bucket boundaries: first[j] is the
 * rank of the first entry whose name does not start below 'A' + j.
 * NULL -> TWIP_ERR_NULL; n > capacity (order's length) or n >
 * TWIP_PARAM_SORT_MAX -> TWIP_ERR_RANGE (nothing written).
 */
twip_status_t twip_param_sort(const twip_param_desc_t *table, uint32_t n, uint8_t *order,
                              uint32_t capacity, uint8_t *first);

/**
 * twip_param_find by binary search over order and first (from
 * twip_param_sort on the same table and n): the same answer, the index of
 * the first entry whose name matches over at most TWIP_PARAM_NAME_MAX chars,
 * or -1, in O(log n) comparisons (within the bucket of name's first char).
 * An answer is always an entry whose whole name compared equal, so arrays
 * that are not twip_param_sort's can miss a name (-1) but never return
 * another entry's index; entries of order >= n give -1.
 */
int32_t twip_param_find_sorted(const twip_param_desc_t *table, uint32_t n, const uint8_t *order,
                               const uint8_t *first, const char *name);

#endif /* TWIP_PARAMS_H */
