/* pfpa_rig_hw.h -- entry points of the ATmega2560 firmware (pfpa_rig_hw.cpp). */
#ifndef PFPA_RIG_HW_H
#define PFPA_RIG_HW_H
void pfpa_setup(void);
void pfpa_loop(void);
#endif
