/* main() for the build without the Arduino core: what the core's main.cpp does,
 * less its init() of timers and ADC, which setup() configures itself anyway. */
void setup(void);
void loop(void);

int main(void)
{
    setup();
    for (;;) {
        loop();
    }
}
