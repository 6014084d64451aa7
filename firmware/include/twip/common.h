/**
 * @file common.h
 * @brief Types shared by every twip firmware module: status codes, the vehicle
 *        state the controllers use, the trajectory reference and the plant
 *        model parameters.
 *
 * Frames: inertial X forward (east-ish), Y left, Z up; heading delta is measured
 * from X towards Y. Tilt theta is positive leaning forward. All floats are
 * float32; every field carries its unit in its name.
 *
 * Headers of this project must stay parseable by cffi after the C preprocessor
 * with TWIP_CDEF defined: system includes go inside #ifndef TWIP_CDEF, no
 * inline functions, no static const objects; sizes are #define integers.
 */
#ifndef TWIP_COMMON_H
#define TWIP_COMMON_H

#ifndef TWIP_CDEF
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#endif

/** Status returned by every fallible firmware call. 0 is success. */
typedef enum {
  TWIP_OK = 0,
  TWIP_ERR_NULL = -1,       /**< a required pointer was NULL */
  TWIP_ERR_NAN = -2,        /**< a value was NaN or infinite */
  TWIP_ERR_RANGE = -3,      /**< a value was outside its allowed range */
  TWIP_ERR_INVALID = -4,    /**< malformed input or inconsistent configuration */
  TWIP_ERR_DEGENERATE = -5, /**< geometry/numerics cannot give an answer */
  TWIP_ERR_STATE = -6,      /**< not allowed in the current mode/state */
  TWIP_ERR_NOT_FOUND = -7,  /**< unknown name or index */
  TWIP_ERR_TYPE = -8,       /**< value of the wrong type */
  TWIP_ERR_UNAVAILABLE = -9 /**< not built into this library (e.g. the link with TWIP_LINK=OFF) */
} twip_status_t;

/** Short human-readable name of a status code (static string, never NULL). */
const char *twip_status_str(int status);

/** The vehicle state the controllers act on (axle centre, body tilt). */
typedef struct {
  float x_m;              /**< axle-centre position X */
  float y_m;              /**< axle-centre position Y */
  float delta_rad;        /**< heading, wrapped to (-pi, pi] */
  float v_mps;            /**< forward speed of the axle centre */
  float w_radps;          /**< yaw rate omega = d(delta)/dt */
  float theta_rad;        /**< tilt, positive leaning forward */
  float theta_rate_radps; /**< tilt rate */
} twip_state_t;

/** A reference point of a trajectory with the derivatives the controllers use. */
typedef struct {
  float x_m, y_m;      /**< reference position */
  float delta_rad;     /**< reference heading, wrapped to (-pi, pi] */
  float v_mps;         /**< reference forward speed v_r */
  float w_radps;       /**< reference yaw rate omega_r */
  float dv_mps2;       /**< d(v_r)/dt */
  float dw_radps2;     /**< d(omega_r)/dt */
} twip_ref_t;

/** Physical parameters of the vehicle (docs/model.md section 1.2). */
typedef struct {
  float m_kg;          /**< body mass m */
  float mw_kg;         /**< mass of each wheel M_w */
  float r_m;           /**< wheel radius r */
  float l_m;           /**< axle to body CoM l */
  float jw_kgm2;       /**< wheel inertia about its axle J_w */
  float jtheta_kgm2;   /**< body pitch inertia about the CoM J_theta */
  float jdelta_kgm2;   /**< body yaw inertia J_delta */
  float d_m;           /**< half the distance between the wheels D */
  float g_mps2;        /**< gravity g */
  float jm_kgm2;       /**< each wheel's gearmotor rotor reflected to the wheel, J_rotor N^2,
                            turning with the wheel relative to the body (docs/model.md
                            section 1.8); 0: none (Table 1: the paper's model) */
} twip_plant_params_t;

/** Table 1 of the paper (docs/model.md section 1.2), as an initializer, so every const
 *  default config that embeds the model uses the one set of numbers (C does
 *  not allow one const object to initialise another). */
#define TWIP_PLANT_PARAMS_TABLE1                                              \
  {                                                                           \
    .m_kg = 2.0f, .mw_kg = 0.03f, .r_m = 0.04f, .l_m = 0.1f,                  \
    .jw_kgm2 = 3.17e-5f, .jtheta_kgm2 = 0.003f, .jdelta_kgm2 = 0.002f,        \
    .d_m = 0.17f, .g_mps2 = 9.8f                                              \
  }

/** Table 1 of the paper (docs/model.md section 1.2). */
extern const twip_plant_params_t twip_plant_params_default;

/** Wrap an angle to (-pi, pi]. Non-finite input is returned unchanged. */
float twip_wrap_pi(float a_rad);

/** True when x is neither NaN nor infinite. */
bool twip_isfinite(float x);

#endif /* TWIP_COMMON_H */
