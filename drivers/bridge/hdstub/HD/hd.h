/* A stub of the OpenHaptics HD API (3D Systems), for building and running hapticalign_bridge where
 * the SDK and a Touch are absent (the tests). Only what the bridge calls is here. Names, types,
 * signatures and numeric values are those of the SDK's HD/hdDefines.h, HD/hdDevice.h and
 * HD/hdScheduler.h (OpenHaptics 3.x); the behaviour is scripted by a trajectory file (hdstub.c).
 * This is not the SDK: build the real bridge with `make bridge` against the vendor's headers.
 */
#ifndef HDSTUB_HD_H
#define HDSTUB_HD_H

#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

/* hdDefines.h: types */
typedef unsigned int HDuint;
typedef unsigned char HDboolean;
typedef unsigned long HDulong;
typedef unsigned short HDushort;
typedef int HDint;
typedef float HDfloat;
typedef double HDdouble;
typedef long HDlong;
typedef char HDchar;
typedef unsigned int HDerror;
typedef unsigned int HDenum;
typedef const char *HDstring;
typedef unsigned int HHD;

typedef struct {
    HDerror errorCode;      /* the HD_ error code */
    int internalErrorCode;  /* the original internal device-generated error */
    HHD hHD;                /* the current device when the error occurred */
} HDErrorInfo;

/* hdDefines.h: error codes */
#define HD_SUCCESS                         0x0000
#define HD_INVALID_ENUM                    0x0100
#define HD_INVALID_VALUE                   0x0101
#define HD_INVALID_OPERATION               0x0102
#define HD_BAD_HANDLE                      0x0104
#define HD_WARM_MOTORS                     0x0200
#define HD_EXCEEDED_MAX_FORCE              0x0201
#define HD_DEVICE_FAULT                    0x0300
#define HD_DEVICE_ALREADY_INITIATED        0x0301
#define HD_COMM_ERROR                      0x0302
#define HD_COMM_CONFIG_ERROR               0x0303
#define HD_TIMER_ERROR                     0x0304
#define HD_ILLEGAL_BEGIN                   0x0400
#define HD_ILLEGAL_END                     0x0401
#define HD_SCHEDULER_FULL                  0x0501

/* hdDefines.h: get parameters */
#define HD_CURRENT_BUTTONS                 0x2000
#define HD_CURRENT_INKWELL_SWITCH          0x2002
#define HD_CURRENT_TRANSFORM               0x2052
#define HD_CURRENT_JOINT_ANGLES            0x2100
#define HD_CURRENT_GIMBAL_ANGLES           0x2150

/* hdDefines.h: miscellaneous */
#define HD_MAX_SCHEDULER_PRIORITY          0xffff
#define HD_MIN_SCHEDULER_PRIORITY          0
#define HD_DEFAULT_SCHEDULER_PRIORITY      ((HD_MAX_SCHEDULER_PRIORITY + HD_MIN_SCHEDULER_PRIORITY) / 2)
#define HD_CALIBRATION_OK                  0x5000
#define HD_CALIBRATION_NEEDS_UPDATE        0x5001
#define HD_DEVICE_BUTTON_1                 (1 << 0)
#define HD_DEVICE_BUTTON_2                 (1 << 1)
#define HD_INVALID_HANDLE                  0xFFFFFFFF
#define HD_DEFAULT_DEVICE                  NULL

/* hdDevice.h */
HHD hdInitDevice(HDstring pConfigName);
void hdDisableDevice(HHD hHD);
HHD hdGetCurrentDevice(void);
void hdBeginFrame(HHD hHD);
void hdEndFrame(HHD hHD);
HDErrorInfo hdGetError(void);
#define HD_DEVICE_ERROR(X) (((X).errorCode) != HD_SUCCESS)
void hdGetIntegerv(HDenum pname, HDint *params);
void hdGetDoublev(HDenum pname, HDdouble *params);
HDenum hdCheckCalibration(void);

/* hdScheduler.h */
typedef unsigned int HDCallbackCode;
#define HD_CALLBACK_DONE     0
#define HD_CALLBACK_CONTINUE 1
#define HDCALLBACK
typedef HDCallbackCode (HDCALLBACK *HDSchedulerCallback)(void *pUserData);
typedef unsigned long HDSchedulerHandle;
void hdStartScheduler(void);
void hdStopScheduler(void);
void hdSetSchedulerRate(HDulong nRate);
HDSchedulerHandle hdScheduleAsynchronous(HDSchedulerCallback pCallback, void *pUserData, HDushort nPriority);
void hdUnschedule(HDSchedulerHandle hHandle);

#ifdef __cplusplus
}
#endif

#endif
